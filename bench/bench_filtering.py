"""Benchmark: does the keypoint filter make resting hands steady and keep real motion? (issue 14)

    .venv/bin/python bench/bench_filtering.py [--no-score] [--cache var/bench-filtering]

Prints tables, raw (``filtering.UNFILTERED``) vs filtered (``FilterParams()`` defaults):

1. resting real hands (../shared/media; still stretches: ``still_stretches``, or a shaken still
   image) -> median frame-to-frame change and per-angle SD pooled over stretches, on the TUNED
   clips (chosen on these: the cube clip and shaken frames of it) and HELD-OUT ones, apart;
2. real clips' valid frames (finger angles all finite; the pipeline's valid) raw vs filtered;
   real arm ranges: elbow and shoulder p5–p95 spreads before/after (not flattened), and the
   wrist's median frame-to-frame change (a hand fit alternating frame by frame shows there);
3. synthetic finger closures (0.2 s), arm cycles (1–2 s) and slow finger ramps with depth noise
   matched to the real resting noise, exact 2D and then with the real resting 2D jitter too
   (``image_jitter``; the slow gate reads the 2D's jitter) -> range and peak angular velocity
   vs the known values, also as measures noise cannot inflate, and the filter alone without
   noise (SYNTHETIC; the arm rows show the body's slow gate once kinematics filters the body
   with ``filtering.filter_body``);
4. the score: held-out synthetic healthy subjects and impaired variants against references
   built raw and filtered (SYNTHETIC; ``--no-score`` skips this ~3 min part);
5. time: filtering's share of the analysis time.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("GLOG_minloglevel", "2")
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / "var" / "numba-cache"))
MEDIA = Path(os.environ.get("BBT_MEDIA_DIR", ROOT.parent / "shared" / "media"))

from worker.pipeline import filtering  # noqa: E402
from worker.pipeline.filtering import UNFILTERED, FilterParams  # noqa: E402
from worker.pipeline.kinematics import (  # noqa: E402
    ANGLE_NAMES,
    FINGER_ANGLES,
    KinematicsParams,
    compute_angles,
    finger_angles,
)

FS = 22.0
INDEX_PIP = ANGLE_NAMES.index("index_pip")
BOTH = (UNFILTERED, FilterParams())  # raw, filtered (the defaults)
# (clip, how): "pipeline" = worker.pipeline.analysis (Pose + Hands, the tested hand), "hands" =
# MediaPipe Hands alone (the body is out of view in these clips; finger angles need no body),
# "photo" = a real photo of resting hands, or one frame of a clip ("clip.mp4@seconds"), filmed
# by a jittering camera (3 s of sub-pixel shifts, 0.2° turns and sensor noise; the hand truly
# never moves, so the whole clip is a still stretch) through MediaPipe Hands.
TUNED = [
    ("seated_reach_grasp_cube_aruco.mp4", how, h) for how, h in
    (("pipeline", "left"), ("pipeline", "right"), ("hands", "Left"), ("hands", "Right"))
] + [(f"seated_reach_grasp_cube_aruco.mp4@{s}", "photo", h) for s in (0.5, 1.5, 2.5, 3.5, 4.5, 5.5)
     for h in ("Left", "Right")]  # fmt: skip
HELD_OUT = [
    ("hands_at_table_overshoulder_1080p.mp4", "hands", "Left"),
    ("single_hand_reaching_360p.mp4", "hands", "Left"),
    ("upper_body_thumbs_up_720p.mp4", "hands", "Left"),
    ("upper_body_thumbs_up_720p.mp4", "pipeline", "right"),
    ("desk_box_resting_hands.png", "photo", "Left"),
] + [(f"{c}@{s}", "photo", "Left") for c, s in (
    ("hands_at_table_overshoulder_1080p.mp4", 1.0), ("upper_body_thumbs_up_720p.mp4", 4.0),
    ("single_hand_reaching_360p.mp4", 2.0))]  # fmt: skip
# HELD_OUT was looked at once with an earlier stillness gate, which was then changed, so it is
# no longer untouched; these other frames were run only once, at the end, for the report.
HELD_OUT_FRESH = [(f"{c}@{s}", "photo", "Left") for c, s in (
    ("hands_at_table_overshoulder_1080p.mp4", 2.5), ("upper_body_thumbs_up_720p.mp4", 1.5),
    ("upper_body_thumbs_up_720p.mp4", 6.5), ("single_hand_reaching_360p.mp4", 6.0))]  # fmt: skip
# v1 and v2 were looked at while building the mode check; these frames were run once at its end,
# then after the track-start check (chosen on TUNED; its example came from v3: no longer fresh).
# The hand-fit check's thresholds: no false marks on TUNED; its wrong fits came from v1's
# thumbs-up pipeline clip and v2's @6.5 (both seen before): neither is held out for it.
HELD_OUT_V3 = [(f"{c}@{s}", "photo", "Left") for c, s in (
    ("hands_at_table_overshoulder_1080p.mp4", 0.5), ("hands_at_table_overshoulder_1080p.mp4", 3.0),
    ("upper_body_thumbs_up_720p.mp4", 2.5), ("upper_body_thumbs_up_720p.mp4", 5.5),
    ("single_hand_reaching_360p.mp4", 4.0))]  # fmt: skip


def _pipeline_pose(clip: str, hand: str):
    from worker.pipeline import analysis, video

    params = analysis.AnalysisParams()
    info = video.probe(MEDIA / clip, params.video)
    return analysis.estimate_poses(MEDIA / clip, info, hand, params)[0]  # type: ignore[arg-type]


def _hands(frames: Iterator[tuple[np.ndarray, float]], label: str) -> dict[str, np.ndarray]:
    """MediaPipe Hands (model_complexity 1, tracking) over (rgb, px scale) frames: one hand."""
    import mediapipe as mp

    hands = mp.solutions.hands.Hands(static_image_mode=False, model_complexity=1, max_num_hands=2)
    out: dict[str, list[Any]] = {"hand_image": [], "hand_world": [], "score": []}
    for rgb, scale in frames:
        h, w = rgb.shape[:2]
        res = hands.process(rgb)
        got: tuple[Any, ...] = (np.full((21, 2), np.nan), np.full((21, 3), np.nan), 0.0)
        for lm, wl, hd in zip(res.multi_hand_landmarks or [], res.multi_hand_world_landmarks or [],
                              res.multi_handedness or [], strict=False):  # fmt: skip
            if hd.classification[0].label == label:
                got = (np.array([(p.x * w / scale, p.y * h / scale) for p in lm.landmark]),
                       np.array([(p.x, p.y, p.z) for p in wl.landmark]),
                       hd.classification[0].score)  # fmt: skip
        for key, v in zip(out, got, strict=True):
            out[key].append(v)
    hands.close()
    return {k: np.array(v) for k, v in out.items()}


def _frames(clip: str) -> Iterator[tuple[np.ndarray, float]]:
    from worker.pipeline import decode, video

    vp = video.VideoParams()
    info = video.probe(MEDIA / clip, vp)
    for fr in decode.iter_frames(MEDIA / clip, info, vp, max_side=1280):
        yield fr.rgb, fr.scale


def _shaken(source: str, frames: int = 66) -> Iterator[tuple[np.ndarray, float]]:
    """A photo (upscaled 2×: it is small) or the frame at "clip.mp4@seconds", seen by a camera
    shaking a little: sub-pixel shifts, 0.2° turns, 0.3 % zoom, sensor noise (seed 0)."""
    import cv2

    if "@" in source:
        clip, at = source.split("@")
        img = next(rgb for i, (rgb, _) in enumerate(_frames(clip)) if i / FS >= float(at))
    else:
        img = cv2.cvtColor(cv2.imread(str(MEDIA / source)), cv2.COLOR_BGR2RGB)
        img = cv2.resize(img, None, fx=2.0, fy=2.0, interpolation=cv2.INTER_CUBIC)
    h, w = img.shape[:2]
    rng = np.random.default_rng(0)
    for _ in range(frames):
        a, sc = np.radians(rng.normal(0, 0.2)), 1 + rng.normal(0, 0.003)
        M = np.array([[sc * np.cos(a), -sc * np.sin(a), 0], [sc * np.sin(a), sc * np.cos(a), 0]])
        M[:, 2] = (np.eye(2) - M[:, :2]) @ [w / 2, h / 2] + rng.normal(0, 0.7, 2)
        fr = cv2.warpAffine(img, M, (w, h), borderMode=cv2.BORDER_REFLECT).astype(float)
        yield np.clip(fr + rng.normal(0, 2.0, fr.shape), 0, 255).astype(np.uint8), 1.0


def load(clip: str, how: str, hand: str, cache: Path | None) -> dict[str, np.ndarray]:
    path = cache / f"{clip}-{how}-{hand}.npz" if cache else None
    if path and path.is_file():
        return dict(np.load(path))
    if how == "pipeline":
        seq = _pipeline_pose(clip, hand)
        data = {k: getattr(seq, k) for k in ("times_s", "body_world", "body_image",
                "body_visibility", "hand_world", "hand_image", "hand_score")}  # fmt: skip
        data["notes"] = np.array(seq.notes)
    else:
        data = _hands(_shaken(clip) if how == "photo" else _frames(clip), hand)
    if path:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, **data)
    return data


def still_stretches(
    image: np.ndarray, window: int = 11, tol: float = 0.03
) -> list[tuple[int, int]]:
    """[start, stop) stretches ≥ 1 s where every 2D keypoint's SD over each 0.5 s window is
    ≤ tol palm lengths (absolute positions: the whole hand still, not only its fingers)."""
    palm = np.nanmedian(np.linalg.norm(image[:, 9] - image[:, 0], axis=1))
    m = np.zeros(len(image), bool)
    for t in range(len(image) - window + 1):
        w = image[t : t + window]
        if np.isfinite(w).all() and np.sqrt(w.var(axis=0).sum(axis=1)).max() <= tol * palm:
            m[t : t + window] = True
    return [(a, b) for a, b in filtering.segments(m, 0) if b - a >= FS]


def finger_series(data: dict[str, np.ndarray], fp: FilterParams) -> np.ndarray:
    """(T, 14) finger angles, raw or filtered (filter_hand and depth_doubts, as the pipeline)."""
    hw, hi = data["hand_world"], data["hand_image"]
    ok = np.isfinite(hw).all(axis=(1, 2))
    if fp.method != "none":
        hw = filtering.filter_hand(hw, hi, ok, FS, fp)
    ang = finger_angles(hw)
    if fp.depth_check:
        doubt = filtering.depth_doubts(data["hand_world"], hi, fp)
        for f, name in enumerate(filtering.FINGER_JOINTS):
            cols = [i for i, n in enumerate(FINGER_ANGLES) if n.startswith(name + "_")]
            ang[np.ix_(doubt[:, f], np.array(cols))] = np.nan
    return ang


def resting(clips: list[tuple[str, str, str]], cache: Path | None, title: str) -> None:
    print(f"\n## Resting real hands, {title}")
    variants = {"raw": UNFILTERED, "filtered": FilterParams()}
    rows: dict[str, tuple[list[np.ndarray], list[np.ndarray]]] = {k: ([], []) for k in variants}
    n_frames = 0
    for clip, how, hand in clips:
        data = load(clip, how, hand, cache)
        if how == "photo":  # never moved: every tracked stretch is still
            ok = np.isfinite(data["hand_world"]).all(axis=(1, 2))
            runs = [r for r in filtering.segments(ok, 0) if r[1] - r[0] >= FS]
        else:
            runs = still_stretches(data["hand_image"])
        n_frames += sum(b - a for a, b in runs)
        worst = []
        for name, fp in variants.items():
            ang = finger_series(data, fp)
            for a, b in runs:
                rows[name][0].append(np.abs(np.diff(ang[a:b], axis=0)).ravel())
                rows[name][1].append(np.nanvar(ang[a:b], axis=0))
            worst.append(max((np.nanstd(ang[a:b], axis=0).max() for a, b in runs), default=np.nan))
        print(f"  {clip} ({how}, {hand}): still stretches {runs}; largest angle SD "
              f"{worst[0]:.1f} -> {worst[1]:.1f}")  # fmt: skip
    if not rows["raw"][1]:
        print("  no still stretch found")
        return
    print(f"  {len(rows['raw'][1])} stretches, {n_frames} frames")
    print(f"  {'angle':12s} {'SD raw':>7s} {'SD filt':>7s}   (pooled, degrees)")
    sd = {k: np.sqrt(np.nanmean(np.array(v[1]), axis=0)) for k, v in rows.items()}
    for i, n in enumerate(FINGER_ANGLES):
        print(f"  {n:12s} {sd['raw'][i]:7.2f} {sd['filtered'][i]:7.2f}")
    for k, v in rows.items():
        print(f"  {k:9s} median frame-to-frame change {np.nanmedian(np.concatenate(v[0])):.2f}°, "
              f"largest angle SD {sd[k].max():.2f}°")  # fmt: skip


def arm_spreads(cache: Path | None) -> None:
    from worker.pipeline.pose.base import PoseSequence

    print("\n## Real clips' frames with every finger angle finite, raw -> filtered")
    for clip, how, hand in [c for c in TUNED + HELD_OUT if c[1] != "photo"]:
        d = load(clip, how, hand, cache)
        n = [np.isfinite(finger_series(d, fp)).all(axis=1).sum() for fp in BOTH]
        print(f"  {clip} {how} {hand}: {n[0]} -> {n[1]} of {len(d['hand_image'])}")
    print("\n## Real arm ranges: p5–p95 spread, degrees (valid frames)")
    for clip, how, hand in [c for c in TUNED + HELD_OUT if c[1] == "pipeline"]:
        d = load(clip, how, hand, cache)
        seq = PoseSequence(d["times_s"], d["body_world"], d["body_image"], d["body_visibility"],
                           d["hand_world"], d["hand_image"], d["hand_score"],
                           tuple(str(x) for x in d["notes"]), hand, "mediapipe", (0, 0))  # type: ignore[arg-type]  # fmt: skip
        got = [compute_angles(seq, None, params=KinematicsParams(filtering=fp)) for fp in BOTH]
        both = got[0].valid & got[1].valid  # the same frames before and after
        out = [{n: np.ptp(np.percentile(a.values[both, ANGLE_NAMES.index(n)], [5, 95]))
                for n in ("shoulder", "elbow", "wrist")} for a in got]  # fmt: skip
        step = [np.nanmedian(np.abs(np.diff(a.values[both, ANGLE_NAMES.index("wrist")])))
                for a in got]  # fmt: skip
        print(f"  {clip} {hand} ({both.sum()} frames valid in both; filtered valid "
              f"{got[1].valid.sum()}, raw {got[0].valid.sum()}): " + ", ".join(
              f"{n} {out[0][n]:.1f} -> {out[1][n]:.1f}" for n in out[0])
              + f"; wrist step {step[0]:.1f} -> {step[1]:.1f}")  # fmt: skip


def _kept(got: list[np.ndarray], j: int, truth: np.ndarray, w: int) -> list[list[float]]:
    """Angle ``j`` of each of ``got`` vs the known ``truth`` (T,) degrees: range, peak (5 frames),
    RMS error (degrees), plateau range and peak over ``w`` frames (``synthetic_motion``)."""
    span = np.ptp(truth)
    hi, lo = truth >= truth.max() - 0.02 * span, truth <= truth.min() + 0.02 * span
    g = [a[:, j] for a in got] + [truth]  # the known one last: each measure over its own
    plat = [np.nanmedian(x[hi]) - np.nanmedian(x[lo]) for x in g]
    pk = [[np.nanmax(np.abs(x[n:] - x[:-n])) for x in g] for n in (5, w)]
    return [[(np.nanpercentile(x, 99.5) - np.nanpercentile(x, 0.5)) / span for x in g[:-1]],
            [x / pk[0][-1] for x in pk[0][:-1]],
            [float(np.sqrt(np.nanmean((x - truth) ** 2))) for x in g[:-1]],
            [x / plat[-1] for x in plat[:-1]], [x / pk[1][-1] for x in pk[1][:-1]]]  # fmt: skip


def synthetic_motion(depth_noise_m: float, image_noise_px: float = 0.0) -> None:
    """Known trajectories through the real pipeline code (tests/skeletons). SYNTHETIC."""
    from tests.pipeline.test_filtering import _closing, hand_sequence
    from tests.skeletons import random_angles

    print(f"\n## SYNTHETIC motion, hand depth noise {depth_noise_m * 1000:.1f} mm, hand 2D noise "
          f"{image_noise_px:.2f} px (= mm), body 2 mm (vs the known trajectory; clean = filtered, "
          "on the same skeleton without noise)\n"
          f"  {'trajectory':26s} {'range raw':>9s} {'filt':>5s} {'clean':>5s} {'peak raw':>8s} "
          f"{'filt':>5s} {'clean':>5s} {'RMS raw':>7s} {'filt':>5s} | {'plat. raw':>9s} "
          f"{'filt':>5s} {'peak/w raw':>10s} {'filt':>5s}  w")  # fmt: skip
    rng, T = np.random.default_rng(11), int(8 * FS)
    t = np.arange(T) / FS

    def run(label: str, frames: list[dict[str, float]], seed: int, named: dict[str, Any]):
        noisy = hand_sequence(frames, depth_noise_m, seed, 0.002, image_noise_px)
        clean = hand_sequence(frames, 0.0, seed=seed)
        got = [compute_angles(s, 0.0, params=KinematicsParams(filtering=fp)).values
               for s, fp in ((noisy, BOTH[0]), (noisy, BOTH[1]), (clean, BOTH[1]))]  # fmt: skip
        for name, (truth, dur) in named.items():
            w = max(5, round(FS * dur / 4))  # a quarter of the movement: its fastest part
            r, p, e, pl, pw = _kept(got, ANGLE_NAMES.index(name), truth, w)
            print(f"  {name + ' ' + label:26s} {r[0]:9.0%} {r[1]:5.0%} {r[2]:5.0%} {p[0]:8.0%} "
                  f"{p[1]:5.0%} {p[2]:5.0%} {e[0]:7.2f} {e[1]:5.2f} | {pl[0]:9.0%} {pl[1]:5.0%} "
                  f"{pw[0]:10.0%} {pw[1]:5.0%} {w:2d}")  # fmt: skip

    for period in (1.0, 2.0):
        base, pip = random_angles(rng), np.full(T, 10.0)
        for start in np.arange(0.3, 8 - period, period):  # close in 0.2 s, open 0.3 s later
            i = int(start * FS)
            pip += _closing(T, i, 0.2, 0.0, 50.0) - _closing(T, i + int(0.5 * FS), 0.2, 0.0, 50.0)
        elbow = 70 + 30 * np.sin(2 * np.pi * t / period)
        shoulder = 35 + 12 * np.sin(2 * np.pi * t / period + 1.0)
        frames = [dict(base, index_pip=float(p), elbow=float(e), shoulder=float(s))
                  for p, e, s in zip(pip, elbow, shoulder, strict=True)]  # fmt: skip
        run(f"cycle {period:.0f} s", frames, int(period * 10), {"index_pip": (pip, 0.2),
            "elbow": (elbow, period / 2), "shoulder": (shoulder, period / 2)})  # fmt: skip
    for secs in (1.0, 2.0, 4.0):  # slow, steady flexions: small 2D steps the 2D gate could mistake
        base, pip = random_angles(rng), 10.0 + _closing(T, int(2 * FS), secs, 0.0, 30.0)
        frames = [dict(base, index_pip=float(p)) for p in pip]
        run(f"slow 30° in {secs:.0f} s", frames, int(secs * 7), {"index_pip": (pip, secs)})
    print("  (range = p0.5–p99.5 / known range; peak = fastest change over 5 frames (0.23 s) /"
          " known; 100 % = kept. Both count residual noise's extremes as motion (a 30° ramp in 4 s"
          " changes 2.7° in 5 frames). Right of |, each over the same measure of the known"
          " trajectory: plat. = medians at the known extremes (within 2 %), max minus min (noise"
          " averages out: flattening alone); peak/w = fastest change over w frames, a quarter"
          " of the movement: closure, half cycle, ramp (less noisy). clean: no noise. The 1 s"
          " cycle's holds (0.3 s between 0.2 s closures) are shorter than any 2D window that"
          " could call them slow or still: 6 Hz there, then their angles' TV (hold_tv; with"
          " hold_tv=0 the range counts their noise: 115 %, 8 draws 113-121 %))")  # fmt: skip


def image_jitter(clips: list[tuple[str, str, str]], cache: Path | None) -> float:
    """Real resting hands' 2D noise per joint and axis in the synthetic camera's px (1 mm): the
    median over still stretches of the finger bones' median 2D-length SD / √2, in palm lengths
    × 90 mm (``tests.pipeline.test_filtering.IMAGE_NOISE_PX``; fingertip SDs printed too)."""
    from worker.pipeline.filtering_checks import FINGER_BONES

    bones = [b for finger in FINGER_BONES.values() for b in finger]
    out = []
    for clip, how, hand in clips:
        d = load(clip, how, hand, cache)
        im, ok = d["hand_image"], np.isfinite(d["hand_world"]).all(axis=(1, 2))
        runs = filtering.segments(ok, 0) if how == "photo" else still_stretches(im)
        for a, b in [r for r in runs if r[1] - r[0] >= FS]:
            x = im[a:b]
            palm = np.nanmedian(np.linalg.norm(x[:, 9] - x[:, 0], axis=-1))
            lengths = np.stack([np.linalg.norm(x[:, c] - x[:, p], axis=-1) for p, c in bones])
            sd = np.median(np.nanstd(lengths, axis=1))
            tips = np.sqrt(np.nanvar(x[:, [4, 8, 12, 16, 20]], axis=0).sum(-1))
            out.append(sd / np.sqrt(2) * 90 / palm)
            print(f"  {clip} {how} {hand} [{a}, {b}): palm {palm:.0f} px, fingertip SD "
                  f"{tips.min():.2f}-{tips.max():.2f} px, joint {out[-1]:.2f} mm")  # fmt: skip
    return float(np.median(out))


def matched_noise() -> float:
    """Depth noise (m) whose raw resting finger-angle SD matches the real tuned clips' (~3.4°)."""
    from tests.pipeline.test_filtering import hand_sequence
    from tests.skeletons import random_angles

    rest = random_angles(np.random.default_rng(4))
    best, target = 0.001, 3.4
    for noise in (0.0005, 0.001, 0.0015, 0.002, 0.003):
        seq = hand_sequence([rest] * 88, noise, seed=1)
        a = compute_angles(seq, 0.0, params=KinematicsParams(filtering=UNFILTERED))
        if np.sqrt(np.nanmean(np.nanvar(a.values[:, :14], axis=0))) <= target:
            best = noise
    return best


def scores() -> None:
    from worker.pipeline import reference, scoring, synth
    from worker.pipeline.artifacts import AngleTable

    print("\n## SYNTHETIC scores: held-out healthy (seed 200) and impaired, raw vs filtered")

    def table(seed: int, i: int, fp: FilterParams, cond: str = "healthy", sev: float = 0.0):
        rec = synth.synthetic_recording(seed, i, cond, sev, duration_s=20.0)
        a = compute_angles(rec.pose, rec.pitch_deg, params=KinematicsParams(filtering=fp))
        return rec, AngleTable(a.times_s, a.values, a.valid)

    for name, fp in (("raw", UNFILTERED), ("filtered", FilterParams())):
        members = [(reference.MemberRecording(r.subject.subject_id, r.recording_id, True), t)
                   for r, t in (table(100, i, fp) for i in range(12))]  # fmt: skip
        ref = reference.build_reference(members, version=name, filtering=fp)
        h = [scoring.score_recording(table(200, i, fp)[1], ref, fp).score or np.nan
             for i in range(10)]  # fmt: skip
        print(f"  {name:9s} B {ref.B:.2f}  healthy {min(h):.3f}–{max(h):.3f}  "
              f"(median {np.median(h):.3f})")  # fmt: skip
        for cond in synth.CONDITIONS:
            s = [scoring.score_recording(table(200, 0, fp, cond, sv)[1], ref, fp).score
                 for sv in (0.3, 0.6, 1.0)]  # fmt: skip
            print(f"    {cond:24s} " + "  ".join(f"{x:.3f}" for x in s))


def timing() -> None:
    """Filtering's share of a real analysis: pose (MediaPipe, the slow part) vs kinematics."""
    from worker.pipeline.pose.base import PoseSequence

    clip = "upper_body_thumbs_up_720p.mp4"
    if not MEDIA.is_dir():
        return
    t0 = time.perf_counter()
    seq: PoseSequence = _pipeline_pose(clip, "right")
    pose_s = time.perf_counter() - t0
    out = []
    for fp in (UNFILTERED, FilterParams()):
        t0 = time.perf_counter()
        for _ in range(5):
            compute_angles(seq, None, params=KinematicsParams(filtering=fp))
        out.append((time.perf_counter() - t0) / 5)
    extra = out[1] - out[0]
    print(
        f"\n## Time, {clip} ({len(seq)} frames): pose {pose_s:.1f} s, kinematics raw "
        f"{out[0] * 1000:.0f} ms, filtered {out[1] * 1000:.0f} ms: filtering adds "
        f"{extra * 1000:.0f} ms = {100 * extra / (pose_s + out[0]):.2f} % of the analysis"
    )


def main() -> None:
    from tests.pipeline.test_filtering import IMAGE_NOISE_PX

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-score", action="store_true")
    ap.add_argument("--cache", type=Path, default=None, help="keep pose results here")
    args = ap.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)
    print(f"filter settings: {FilterParams().as_dict()}")
    if MEDIA.is_dir():
        resting(TUNED, args.cache, "TUNED clips (settings chosen on these)")
        resting(HELD_OUT, args.cache, "HELD-OUT v1 (not tuned on; seen once, gate changed since)")
        resting(HELD_OUT_FRESH, args.cache, "HELD-OUT v2 (other frames; seen, mode check after)")
        resting(HELD_OUT_V3, args.cache, "HELD-OUT v3 (other frames; run twice, see above)")
        arm_spreads(args.cache)
        print(
            "\n## Real resting hands' 2D jitter (TUNED): median "
            f"{image_jitter(TUNED, args.cache):.2f} mm, synthetic uses {IMAGE_NOISE_PX}"
        )
    synthetic_motion(matched_noise())  # (no media: the real-clip tables are skipped)
    synthetic_motion(matched_noise(), IMAGE_NOISE_PX)  # the 2D is not exact either
    if not args.no_score:
        scores()
    timing()


if __name__ == "__main__":
    main()
