"""Issue 10 numbers: the patient followed beside a second real person, and hands through
occlusion, before/after, on the tuned clips and on held-out clips no tuning saw.

Clips are built from ../shared/media (see tests/pipeline/people_clips.py); the known answers are
the patient analysed alone, pasted the same way. Prints tables; asserts nothing.

    .venv/bin/python bench/bench_people.py [--occlusion] [--held-out] [--h3] [--h4] [--h5]
        [--cache DIR]

``--occlusion``: only the occlusion table; ``--held-out``: also the set H2 (see
``held_out_rows``; looked at 3 times on 2026-12-15: no longer held out); ``--h3``: the set H3
(``h3_rows``, defined before the hand-ROI work of 2026-12-15 and looked at once after it, to
judge that work, which was then not landed; tuned on since); ``--h4``: the set H4 (``h4_rows``,
defined before the depth-check / arm-visibility / forearm-check work, looked at at its end:
see there); ``--h5``: the set H5 (``h5_rows``, defined before the re-detection's look cap was
chosen, looked at at its end). ``--cache DIR``: keep the clean and "before"
analyses of each clip (keyed by the clip's bytes and the parameters) in DIR, so a tuning loop
re-runs only "after"; a cached clean analysis also pins where the occluders are pasted. The
key holds the settings, not the code: empty DIR when code other than what is being tuned
changes (filtering, kinematics). Off by default.

Noise: any change to the hand search moves the tuned occlusion rows by several frames each,
chaotically (the hand model's fit depends on the exact crop): the same code with the search
square 1.38-1.42 shoulder widths instead of 1.4 gave 381-396 of the 451 "seen" frames valid.
Judge a change paired over such perturbations, not on one run.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import sys
import tempfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("GLOG_minloglevel", "2")

from tests.pipeline import people_clips as pc  # noqa: E402
from worker.pipeline import analysis, kinematics, result_warnings, video  # noqa: E402
from worker.pipeline.errors import PoseError  # noqa: E402
from worker.pipeline.pose.base import BODY_INDEX, Hand, PoseSequence  # noqa: E402

MEDIA = ROOT.parent / "shared" / "media"
FPS = 15.0
VIDEO = video.VideoParams(fps=FPS, min_duration_s=1.0)
AFTER = analysis.AnalysisParams(video=VIDEO)
BEFORE = analysis.AnalysisParams(
    video=VIDEO, people=False, max_hand_gap_frames=0,
    backend_options=(("follow_hand", False), ("max_num_hands", 1), ("reacquire", False),
                     ("widen_lost", 1.0)),
)  # fmt: skip
# name: (patient placement, other placement, other drawn in front, shift, held out)
COMPOSITES = {
    "A (tuned)": (pc.Placement(0.55, (128, 120), False, 1280),
                  pc.Placement(0.5, (-150, 150), True, 1280), True, 7, False),
    "B (tuned)": (pc.Placement(0.55, (128, 120), False, 1280),
                  pc.Placement(0.5, (-90, 150), True, 1280), False, 10, False),
    "C (held out)": (pc.Placement(0.5, (-40, 170), False, 1280),
                     pc.Placement(0.48, (330, 160), False, 1280), True, 12, True),
}  # fmt: skip


def mid(body: np.ndarray) -> np.ndarray:
    return 0.5 * (body[:, BODY_INDEX["left_shoulder"]] + body[:, BODY_INDEX["right_shoulder"]])


def composite_row(name: str, src: list[np.ndarray], tmp: Path) -> list[str]:
    at_p, at_o, front, shift, _ = COMPOSITES[name]
    other = src[shift:] + src[:shift]
    alone = analysis.analyze(pc.write(tmp / "alone.mp4", pc.composite(src, None, (960, 540), at_p),
                                      FPS), "right", AFTER)  # fmt: skip
    two = pc.write(tmp / "two.mp4", pc.composite(src, other, (960, 540), at_p, at_o, front), FPS)
    sw = float(np.nanmedian(np.linalg.norm(np.diff(alone.pose.body_image[:, :2], axis=1), axis=2)))
    row = [name]
    face = at_p.map(np.array([610.0, 330.0]))  # the patient's face, as a therapist would click
    auto = _view(two, AFTER)[1]
    row_auto = "patient" if auto is not None and auto.patient is not None and abs(
        auto.tracks[auto.patient].last().centre[0] - face[0]) < 100 else "other"  # fmt: skip
    if auto is not None:
        clear = "clear" if auto.margin >= 0.25 else "UNCLEAR, flagged"
        row_auto += (f" ({auto.rule}/{auto.decided_by}, margin {auto.margin:.2f}, "
                     f"led on {auto.wins:.0%} of samples: {clear})")  # fmt: skip
    for params in (BEFORE, AFTER):
        view = _view(two, params, (float(face[0]), float(face[1])))[0]
        got = analysis.estimate_poses(two, video.probe(two, VIDEO), "right", params,
                                      view=view)[0]  # fmt: skip
        n = len(got)
        truth = mid(alone.pose.body_image)[:n]
        ok = np.isfinite(mid(got.body_image)).all(1) & np.isfinite(truth).all(1)
        on = (np.linalg.norm(mid(got.body_image) - truth, axis=1)[ok] < 0.25 * sw).mean()
        mine = alone.pose.hand_image[:n, 0]
        src_hand = at_p.unmap(alone.pose.hand_image[:, 0])
        theirs = at_o.map(src_hand[(np.arange(n) + shift) % len(src_hand)])
        hand = got.hand_image[:, 0]
        both = np.isfinite(hand).all(1) & np.isfinite(mine).all(1) & np.isfinite(theirs).all(1)
        # Where the two real hands lie on each other, a position cannot tell whose it is.
        both &= np.linalg.norm(mine - theirs, axis=1) >= 0.1 * sw
        dm = np.linalg.norm(hand - mine, axis=1)[both]
        dt = np.linalg.norm(hand - theirs, axis=1)[both]
        row += [f"{ok.mean():.2f}", f"{on:.2f}", f"{((dm < dt) & (dm < 0.35 * sw)).mean():.2f}"]
    return [*row, row_auto]


def _view(
    path: Path, params: analysis.AnalysisParams, at: tuple[float, float] | None = None
) -> tuple[Any, Any]:
    """(the patient view, the people found) for ``params``; ``at`` = the user's point."""
    from worker.pipeline.camera import Calibration
    from worker.pipeline.pose import follow

    if not params.people:
        return None, None
    info = video.probe(path, VIDEO)
    found = follow.find_people(path, info, VIDEO, params.model_max_side, 6, Calibration(None),
                               person_at=at)  # fmt: skip
    view = follow.patient_view(found, (info.width, info.height)) if found else None
    return view, found


def tracked(pose: PoseSequence) -> float:
    arm = [BODY_INDEX[f"{pose.hand}_{j}"] for j in ("shoulder", "elbow", "wrist")]
    return float(((pose.hand_score >= 0.5) & (pose.body_visibility[:, arm] >= 0.5).all(1)).mean())


CACHE: Path | None = None  # --cache DIR


def _analyze(clip: Path, hand: Hand, params: analysis.AnalysisParams, cache: bool) -> Any:
    """``analysis.analyze``, from ``CACHE`` when ``cache`` (a PoseError is returned, not
    raised, so that it is cached too)."""
    key = hashlib.sha1(clip.read_bytes() + repr((hand, params)).encode()).hexdigest()
    path = CACHE / f"{key}.pkl" if CACHE and cache else None
    if path and path.is_file():
        return pickle.loads(path.read_bytes())
    try:
        r: Any = analysis.analyze(clip, hand, params)
    except PoseError as exc:  # "never tracked together": nothing valid
        r = exc
    if path:
        path.write_bytes(pickle.dumps(r))
    return r


def _seen_valid(a: kinematics.Angles, seen: np.ndarray) -> str:
    return f"{a.valid[seen].mean():.2f}" if seen.any() else "-"


def occlusion_rows(
    label: str,
    frames: list[np.ndarray],
    fps: float,
    tmp: Path,
    hand: Hand = "right",
    extra: tuple[tuple[Any, ...], ...] = (),
    only_extra: bool = False,
) -> list[list[str]]:
    """Table rows of one clip: clean, then each occluder (``extra``: (name, occluder whose
    geometry it takes, colour[, shift, length scale, width scale]): the shift moves its centre
    by that many of its own direction vectors (the forearm for the brace, the palm for the
    others); ``only_extra``: leave out the three standard occluders)."""
    vp = video.VideoParams(fps=fps, min_duration_s=1.0)
    after = analysis.AnalysisParams(video=vp)
    before = analysis.AnalysisParams(video=vp, people=False, max_hand_gap_frames=0,
                                     backend_options=BEFORE.backend_options)  # fmt: skip
    clean = _analyze(pc.write(tmp / "clean.mp4", frames, fps), hand, after, True)
    spec = pc.occluders(clean.pose)
    for name, like, colour, *geometry in extra:
        centres, along, length, width = spec[like][:4]
        shift, length_scale, width_scale = geometry or (0.0, 1.0, 1.0)
        spec[name] = (centres + shift * along, along, length_scale * length,
                      width_scale * width, colour)  # fmt: skip
    if only_extra:
        spec = {name: spec[name] for name, *_ in extra}
    h = pc.nearest_filled(clean.pose.hand_image)
    size = float(np.median(np.linalg.norm(h[:, 9] - h[:, 0], axis=1)))  # palm, px
    arm_in = result_warnings.arm_in_picture(clean.pose)  # a joint beyond the edge: a guess
    rows = [[f"{label} clean", f"{tracked(clean.pose):.2f}", f"{clean.angles.valid.mean():.2f}",
             f"elbow+wrist in the image on {(arm_in & clean.angles.valid).sum()} of "
             f"{clean.angles.valid.sum()} valid frames"]]  # fmt: skip
    for name, (centres, along, length, width, colour) in spec.items():
        occ = pc.band(frames, centres, along, length, width, colour)
        # The denominator, explicit: frames the clean clip measures and on which the occluder,
        # where it was pasted, leaves every finger in view (<= 2 of its 4 points under it).
        covered = pc.under(pc.band_quads(centres, along, length, width), h)
        seen = pc.fingers_seen(covered) & clean.angles.valid
        clip = pc.write(tmp / f"{name}.mp4", occ, fps)
        row = [f"{label} {name}"]
        for params in (before, after):
            r = _analyze(clip, hand, params, params is before)
            if isinstance(r, PoseError):
                row += ["0.00", "0.00 (no track)"]
                continue
            row += [f"{tracked(r.pose):.2f}", f"{r.angles.valid.mean():.2f}"]
        row.append(f"{_seen_valid(r.angles, seen)} of {seen.sum()}")
        row.append(f"{_seen_valid(r.angles, seen & arm_in)} of {(seen & arm_in).sum()}")
        both = r.angles.valid & clean.angles.valid
        d = np.abs(r.angles.values - clean.angles.values)
        # Same 2D reading of the hand as on the clean clip (mean keypoint distance under half
        # a palm): a difference there is the occluder changing the model's 3D hand.
        dist = np.linalg.norm(r.pose.hand_image - clean.pose.hand_image, axis=2).mean(1)
        same = dist < 0.5 * size
        for m in (both, both & same, both & ~same):
            row.append(f"{np.median(d[m]):.1f} (n={m.sum()})" if m.any() else "-")
        # Valid frames whose hand is not where the clean clip's is (its wrist over 0.8 palm
        # lengths away): a hand model slid down the forearm, counted valid all the same.
        wrist = np.linalg.norm(r.pose.hand_image[:, 0] - clean.pose.hand_image[:, 0], axis=1)
        row.append(f"{(r.angles.valid & (wrist > 0.8 * size)).sum()} of {r.angles.valid.sum()}")
        rows.append(row)
    return rows


def print_rows(rows: list[list[str]]) -> None:
    for r in rows:
        if len(r) == 4:
            print(f"{r[0]:<34}{'':>19}{r[1] + ' / ' + r[2]:>17}   {r[3]}")
        else:
            print(f"{r[0]:<34}{r[1] + ' / ' + r[2]:>19}{r[3] + ' / ' + r[4]:>17}{r[5]:>12}"
                  f"{r[6]:>12}{r[7]:>13}{r[8]:>13}{r[9]:>13}{r[10]:>12}")  # fmt: skip


def composites() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="bbt-people-"))
    src = pc.read_frames(MEDIA / "upper_body_thumbs_up_720p.mp4", FPS, 3.0, 1.0)
    print("Composite (two real people, 960x540, 3 s at 15 fps); per run: frames with a body,")
    print("shoulders on the patient (< 0.25 shoulder widths), tested hand the patient's;")
    print("(hand: on frames where the two real hands are >= 0.1 shoulder widths apart);")
    print("after = the patient given by a point on her face; auto = whom the rule chose\n")
    print(f"{'clip':<14}{'before: body  shoulders  hand':>32}{'after: body  shoulders  hand':>32}"
          "   auto")  # fmt: skip
    for name in COMPOSITES:
        r = composite_row(name, src, tmp)
        print(f"{r[0]:<14}{r[1]:>14}{r[2]:>11}{r[3]:>7}{r[4]:>14}{r[5]:>11}{r[6]:>7}   {r[7]}")


def occlusion(held_out: bool, h3: bool = False, h4: bool = False, h5: bool = False) -> None:
    tmp = Path(tempfile.mkdtemp(prefix="bbt-people-"))
    print("\nOcclusion: tracked = hand measured and arm seen; valid = after kinematics (all")
    print("frames); seen = valid after on the frames the clean clip measures where the occluder")
    print("leaves every finger in view; +arm = the same on those of them whose clean elbow and")
    print("wrist lie inside the image (a joint beyond the edge is the model's guess); angles =")
    print("median |after - clean| degrees on frames valid in both: all, then by whether the")
    print("hand's 2D reading stayed the clean one's; elsewhere = valid frames (of all valid)")
    print("whose hand wrist lies over 0.8 palm lengths from the clean clip's (a slid fit)\n")
    print(f"{'clip':<34}{'tracked/valid before':>19}{'after':>17}{'seen':>12}{'+arm':>12}"
          f"{'angles':>13}{'same 2D':>13}{'other 2D':>13}{'elsewhere':>12}")  # fmt: skip
    seated = pc.read_frames(MEDIA / "seated_reach_grasp_cube_aruco.mp4", 10.0, 5.5)
    seated = [cv2.resize(f, (520, 476), interpolation=cv2.INTER_CUBIC) for f in seated]
    thumbs = pc.read_frames(MEDIA / "upper_body_thumbs_up_720p.mp4", 22.0, 3.0, 1.0)
    thumbs = [cv2.resize(f, (960, 540), interpolation=cv2.INTER_AREA) for f in thumbs]
    # Looked at after the hand track's tuning (the held-out of that work), tuned on since.
    fresh = pc.read_frames(MEDIA / "upper_body_thumbs_up_720p.mp4", 22.0, 3.0, 4.5)
    fresh = [cv2.resize(f, (960, 540), interpolation=cv2.INTER_AREA) for f in fresh]
    for label, frames, fps in (("seated (tuned)", seated, 10.0),
                               ("thumbs 1-4 (tuned)", thumbs, 22.0),
                               ("thumbs 4.5-7.5 (tuned)", fresh, 22.0)):  # fmt: skip
        print_rows(occlusion_rows(label, frames, fps, tmp))
    if held_out:
        print_rows(held_out_rows(tmp))
    if h3:
        print_rows(h3_rows(tmp))
    if h4:
        print_rows(h4_rows(tmp))
    if h5:
        print_rows(h5_rows(tmp))


def held_out_rows(tmp: Path) -> list[list[str]]:
    """H2, defined before issue 10's last occlusion work and measured once after it: the
    thumbs clip 2.0-7.5 s mirrored, full 1280x720, 15 fps, the left hand tested (the media
    folder holds no other clip where the pose finds an arm), plus a light-coloured brace."""
    frames = pc.read_frames(MEDIA / "upper_body_thumbs_up_720p.mp4", 15.0, 5.5, 2.0)
    frames = [np.ascontiguousarray(cv2.flip(f, 1)) for f in frames]
    extra = (("brace light", "brace", (215, 200, 175)),)
    return occlusion_rows("H2 mirrored (held out)", frames, 15.0, tmp, "left", extra)


def h3_rows(tmp: Path) -> list[list[str]]:
    """H3, defined on 2026-12-15 before the hand-ROI work and looked at once after it, on clip
    geometries no tuning used (chosen before looking): the seated clip mirrored, upscaled 3x
    (780x714, not the tuned 2x), 10 fps, the left hand tested; and the thumbs clip 0.5-7.5 s at
    12 fps, shrunk to 640x360 (a smaller hand than any tuned clip), the right hand tested.
    Both with the light brace too. The thumbs frames overlap windows tuned on at other sizes
    and rates: the media folder holds no other clip where the pose finds an arm.

    Looked at once (2026-12-15, 14:40 UTC, filtering as of 13:56): with the code kept, valid on
    the "seen" frames: seated brace 0.94 of 51, bar 0.98 of 50, block 0.92 of 50, light brace
    0.94 of 51; thumbs brace 0.91 of 57, bar 0.56, block 0.82, light brace 0.60 (on the 14 with
    elbow and wrist in the picture: 0.86, 0.79, 0.57, 1.00)."""
    extra = (("brace light", "brace", (215, 200, 175)),)
    seated = pc.read_frames(MEDIA / "seated_reach_grasp_cube_aruco.mp4", 10.0, 5.5)
    seated = [cv2.resize(np.ascontiguousarray(cv2.flip(f, 1)), (780, 714),
                         interpolation=cv2.INTER_CUBIC) for f in seated]  # fmt: skip
    small = pc.read_frames(MEDIA / "upper_body_thumbs_up_720p.mp4", 12.0, 7.0, 0.5)
    small = [cv2.resize(f, (640, 360), interpolation=cv2.INTER_AREA) for f in small]
    rows = occlusion_rows("H3 seated mirrored 3x", seated, 10.0, tmp, "left", extra)
    return rows + occlusion_rows("H3 thumbs 640x360 12fps", small, 12.0, tmp, "right", extra)


def h4_rows(tmp: Path) -> list[list[str]]:
    """H4, defined on 2026-12-15 at 16:35 UTC, before the issue-10 work on the depth check, the
    arm visibility and the hand-forearm check, to be looked at once at its end (chosen before
    looking; no run of it before then): clip geometries and occluder placements no set used so
    far. The seated clip unmirrored, upscaled 2.5x (650x594, even for the encoder), 12 fps,
    the right hand; the thumbs clip 0.2-6.2 s mirrored, 800x450, 18 fps, the left hand. On
    each, occluders moved and resized from the standard ones: the brace 0.2 forearm further up
    and 1.3x wider, a skin-coloured brace where the standard one lies, the bar 0.25 palm
    nearer the knuckles and 1.2x wider, the block 1.3x larger. The frames overlap windows
    tuned on at other sizes, rates and mirrorings: the media folder holds no other clip where
    the pose finds an arm.

    Looked at (2026-12-15, 17:08 UTC, filtering as of 16:33; "before" = the code of 16:33, run
    before any tuning and not read until then): valid on the "seen" frames, seated brace high
    1.00 -> 1.00, brace skin 0.95 -> 0.95, bar low 0.83 -> 0.83, block big 0.89 -> 0.89;
    thumbs brace high 0.95 -> 0.96, brace skin 0.72 -> 1.00, bar low 0.77 -> 0.77, block big
    0.94 -> 0.78, with the forearm check then refusing inside the hand search. That broke the
    composite test (a real hand refused, the search then took the other person's), so the
    refusal moved after the search; looked at a second time with that final code (17:21):
    the same but thumbs block big 0.45 (its 42 refused hands all lay over 0.8 palm lengths from
    the clean clip's hand; valid frames with such a hand 68 -> 28)."""
    extra = (("brace high", "brace", (25, 25, 30), -0.2, 1.0, 1.3),
             ("brace skin", "brace", (190, 150, 125)),
             ("bar low", "bar", (150, 120, 90), -0.25, 1.0, 1.2),
             ("block big", "block", (200, 40, 40), 0.0, 1.3, 1.3))  # fmt: skip
    seated = pc.read_frames(MEDIA / "seated_reach_grasp_cube_aruco.mp4", 12.0, 5.5)
    seated = [cv2.resize(f, (650, 594), interpolation=cv2.INTER_CUBIC) for f in seated]
    thumbs = pc.read_frames(MEDIA / "upper_body_thumbs_up_720p.mp4", 18.0, 6.0, 0.2)
    thumbs = [cv2.resize(np.ascontiguousarray(cv2.flip(f, 1)), (800, 450),
                         interpolation=cv2.INTER_AREA) for f in thumbs]  # fmt: skip
    rows = occlusion_rows("H4 seated 2.5x 12fps", seated, 12.0, tmp, "right", extra, True)
    return rows + occlusion_rows("H4 thumbs mirrored 800x450", thumbs, 18.0, tmp, "left", extra,
                                 True)  # fmt: skip


def h5_rows(tmp: Path) -> list[list[str]]:
    """H5, defined on 2026-12-15 at 22:01 UTC, before the look cap of the re-detection after an
    off-forearm refusal was chosen (``redetect.Redetector``), to be looked at once at its end
    (chosen before looking; no run of it before then): the thumbs clip 1.5-7.5 s, 1120x630,
    16 fps, the right hand unmirrored; the seated clip upscaled 2.2x (572x524), 10 fps, the
    right hand. On each, occluders moved from the standard ones: a grey bar 0.15 palm nearer
    the fingertips and 0.9x as wide, a blue block 0.1 palm nearer the wrist and 1.15x larger,
    a small red block (0.8x). The frames overlap windows tuned on at other sizes and rates.

    Looked at once (2026-12-15, 22:27 UTC), re-detection off then on (cap 16), in two processes
    on the same cached clean clips: valid on the "seen" frames, seated rows the same (bar high
    0.91, block blue 0.85, block small 0.73); thumbs bar high 0.54 -> 0.54, block blue 0.68 ->
    0.69, block small 0.42 -> 0.57. Of the 33 re-detected hands counted valid, 4 lay 0.80-1.06
    palm lengths from the clean clip's hand (over the 0.8 of "elsewhere"; all others 0.02-0.75)."""
    extra = (("bar high", "bar", (90, 90, 95), 0.15, 1.0, 0.9),
             ("block blue", "block", (40, 70, 190), -0.1, 1.15, 1.15),
             ("block small", "block", (200, 40, 40), 0.0, 0.8, 0.8))  # fmt: skip
    seated = pc.read_frames(MEDIA / "seated_reach_grasp_cube_aruco.mp4", 10.0, 5.5)
    seated = [cv2.resize(f, (572, 524), interpolation=cv2.INTER_CUBIC) for f in seated]
    thumbs = pc.read_frames(MEDIA / "upper_body_thumbs_up_720p.mp4", 16.0, 6.0, 1.5)
    thumbs = [cv2.resize(f, (1120, 630), interpolation=cv2.INTER_AREA) for f in thumbs]
    rows = occlusion_rows("H5 seated 2.2x", seated, 10.0, tmp, "right", extra, True)
    return rows + occlusion_rows("H5 thumbs 1120x630 16fps", thumbs, 16.0, tmp, "right", extra,
                                 True)  # fmt: skip


def main() -> None:
    if not MEDIA.is_dir():
        sys.exit(f"media folder not found at {MEDIA}")
    global CACHE
    argv = sys.argv[1:]
    if "--cache" in argv:
        CACHE = Path(argv[argv.index("--cache") + 1])
        CACHE.mkdir(parents=True, exist_ok=True)
    args = set(argv)
    if "--occlusion" not in args:
        composites()
    occlusion("--held-out" in args, "--h3" in args, "--h4" in args, "--h5" in args)


if __name__ == "__main__":
    main()
