"""Calibration cost per recording vs the pose stage (target: calibration ≤ 10 % of pose time).

Makes a 1080p clip from a rendered BBT scene (synthetic: the patient's arm moving over the box),
runs the calibration stage on it as a job does (``analyze_file.calibrate``: the box, then the
marker when the box is not trusted; sampled frames: at most 30, decoded through
decode.iter_frames), plus what a borderline or low-confidence box estimate adds (the per-frame
spread, the first ``automatic.RESTART_COUNT`` edge-fit restarts, or both; all four restarts, run
before 2026-12-15, are timed for comparison), as if this one needed them (a confident estimate
runs the restarts inside the calibration stage, as a check: counted there),
and times the pose backend on a sample of the same frames, scaled to the whole recording.

    .venv/bin/python bench/bench_calibration.py [--seconds 60] [--pose-frames 30] [--seed 5]
        [--repeat 1]

``--repeat`` times the calibration stage that many times and reports the fastest (the shared
machines' load makes a single timing noisy); the load average is printed beside the ratio.
"""

from __future__ import annotations

import argparse
import logging
import os
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from worker.pipeline import decode, video
from worker.pipeline.analyze_file import calibrate
from worker.pipeline.calibration import CalibrationParams, calibrate_video
from worker.pipeline.calibration.automatic import RESTART_COUNT
from worker.pipeline.calibration.boxedges import EdgeFitParams
from worker.pipeline.calibration.boxfit import BoxFitParams
from worker.pipeline.calibration.boxnet import segment_box_net
from worker.pipeline.calibration.frames import still_image
from worker.pipeline.calibration.masks import ConsensusParams, consensus, create_segmenter
from worker.pipeline.calibration.restarts import pose_of, restart_pitches, restart_spread
from worker.pipeline.calibration.scenes import SceneParams, paint_arm, render_scene
from worker.pipeline.calibration.spread import SPREAD_FRAMES, frame_pitch_spread
from worker.pipeline.pose.base import create_estimator
from worker.pipeline.video import TIMELINE_FPS

SILHOUETTE_ONLY = CalibrationParams(point_map_options=(("edges", None),))


def make_clip(path: Path, seconds: float, seed: int) -> tuple[float, float]:
    """Write a 1080p mp4; returns the scene's true (pitch, roll)."""
    scene = render_scene(seed, SceneParams(size=(1920, 1080), occluders=False))
    base = scene.frames[0]
    rng = np.random.default_rng(seed)
    out = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), TIMELINE_FPS, (1920, 1080))
    n = round(seconds * TIMELINE_FPS)
    for k in range(n):
        img = base.copy()
        paint_arm(img, scene.corners_px, rng, phase=2 * np.pi * k / 44)
        out.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    out.release()
    return scene.camera.pitch_deg, scene.camera.roll_deg


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--pose-frames", type=int, default=30)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--backend", default="mediapipe")
    ap.add_argument("--repeat", type=int, default=1, help="time the calibration this many times")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    with tempfile.TemporaryDirectory() as tmp:
        clip = Path(tmp) / "bbt_1080p.mp4"
        pitch, roll = make_clip(clip, args.seconds, args.seed)
        info = video.probe(clip)
        load = os.getloadavg()[0]
        runs = []
        for _ in range(max(1, args.repeat)):
            t0 = time.perf_counter()
            cal = calibrate(clip, info)
            runs.append(time.perf_counter() - t0)
        calib_s = min(runs)
        # The box method alone, with and without its edge refinement (``boxedges``).
        t0 = time.perf_counter()
        box = calibrate_video(clip, info, "auto")
        box_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        plain = calibrate_video(clip, info, "auto", SILHOUETTE_ONLY)
        plain_s = time.perf_counter() - t0

        # The learned mask runs on every sampled frame (``wood.prefer_learned``), inside the
        # calibration time above; timed alone here (first call: torch import and weights).
        sampled = [f.rgb for f in decode.iter_frames(clip, info, stop_index=30)]
        sampled = sampled[: int(cal.details.get("frames_used", 30))]
        t0 = time.perf_counter()
        for rgb in sampled:
            segment_box_net(rgb)
        net_s = time.perf_counter() - t0

        # A borderline box estimate also fits single frames (``spread``); time it as if this
        # one were borderline, on the masks the calibration votes over.
        seg = create_segmenter("wood_color")
        small = (480, 270)  # CalibrationParams.consensus_px on a 16:9 frame
        masks = [cv2.resize(seg.segment(rgb), small, interpolation=cv2.INTER_NEAREST)
                 for rgb in sampled]  # fmt: skip
        con = consensus(masks, ConsensusParams())
        t0 = time.perf_counter()
        spread, _ = frame_pitch_spread(masks, con.kept, (info.width, info.height))
        spread_s = time.perf_counter() - t0
        # A low-confidence one restarts its edge fit (``restarts``); timed the same way, from
        # the box method's own fit (no per-pixel weight: the same cost).
        size = (info.width, info.height)
        still = still_image([sampled[i] for i in np.flatnonzero(con.kept)], 640)
        full = cv2.resize(con.mask, size, interpolation=cv2.INTER_NEAREST) > 0
        d = box.details
        poses = [pose_of(d[k], size) for k in ("silhouette_pose", "box_pose")]
        t0 = time.perf_counter()
        restarts = restart_pitches(still, full, *poses, EdgeFitParams(), BoxFitParams(),
                                   count=RESTART_COUNT)  # fmt: skip
        restart_s = time.perf_counter() - t0
        # all four, as a low-confidence one ran them before 2026-12-15 (for comparison)
        t0 = time.perf_counter()
        four = restart_pitches(still, full, *poses, EdgeFitParams(), BoxFitParams())
        four_s = time.perf_counter() - t0

        est = create_estimator(args.backend)
        frames = [f.rgb for f in decode.iter_frames(clip, info, stop_index=args.pose_frames)]
        est.reset()
        est.estimate(frames[0], "right")  # warm-up
        t0 = time.perf_counter()
        for rgb in frames:
            est.estimate(rgb, "right")
        per_frame = (time.perf_counter() - t0) / len(frames)
    total = video.expected_frame_count(info, video.VideoParams())
    pose_s = per_frame * total
    assert cal.pitch_deg is not None
    rows = [
        ("recording", f"{info.width}x{info.height}, {info.duration_s:.1f} s, {total} frames"),
        ("true pitch / roll (deg)", f"{pitch:.2f} / {roll:.2f}"),
        ("estimated pitch / roll (deg)", f"{cal.pitch_deg:.2f} / {cal.roll_deg:.2f}"),
        ("method / confidence / trusted", f"{cal.method} / {cal.confidence:.2f} / {cal.trusted}"),
        ("calibration frames used", str(cal.details.get("frames_used"))),
        (
            "calibration s (decode + masks + fit)",
            f"{calib_s:.2f}"
            + (f"  (fastest of {', '.join(f'{r:.2f}' for r in runs)})" if len(runs) > 1 else ""),
        ),
        ("  of which masks + fit s", f"{cal.details.get('seconds', float('nan')):.2f}"),
        # a confident box estimate restarts its edge fit inside the calibration, as a check
        ("  edge-fit restarts run by it", str(len(cal.details.get("restart_pitches_deg", [])))),
        ("box method s / pitch (edge-refined fit)", f"{box_s:.2f} / {box.pitch_deg:.2f}"),
        ("box method s / pitch (silhouette only)", f"{plain_s:.2f} / {plain.pitch_deg:.2f}"),
        (f"  of which the learned mask, {len(sampled)} frames s", f"{net_s:.2f}"),
        (f"pose s ({args.backend}, 1 process, {per_frame * 1000:.0f} ms/frame)", f"{pose_s:.1f}"),
        ("calibration / pose", f"{100 * calib_s / pose_s:.1f} %  (target <= 10 %)"),
        ("  load average (1 min) at start / end", f"{load:.2f} / {os.getloadavg()[0]:.2f}"),
        (
            f"per-frame spread check s ({SPREAD_FRAMES} fits, borderline only)",
            f"{spread_s:.2f} (spread {spread:.2f}°)",
        ),
        ("  calibration + spread check / pose", f"{100 * (calib_s + spread_s) / pose_s:.1f} %"),
        (
            f"edge-fit restarts s ({len(restarts)} refinements, confidence < 0.5)",
            f"{restart_s:.2f} (furthest {restart_spread(poses[1].pitch_deg, restarts):.2f}°)",
        ),
        (
            "  calibration + restarts / pose (low confidence)",
            f"{100 * (calib_s + restart_s) / pose_s:.1f} %",
        ),
        (
            "  calibration + spread + restarts / pose (borderline, spread failed)",
            f"{100 * (calib_s + spread_s + restart_s) / pose_s:.1f} %",
        ),
        (
            f"  calibration + all {len(four)} restarts / pose (not run since 2026-12-15)",
            f"{100 * (calib_s + four_s) / pose_s:.1f} %  ({four_s:.2f} s restarts)",
        ),
    ]
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")


if __name__ == "__main__":
    main()
