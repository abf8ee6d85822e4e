"""Benchmark `bbt analyze` against decode-only time on a 1080p clip of ≥ 20 s.

The clip is made from real frames: ../shared/media/upper_body_thumbs_up_720p.mp4 upscaled to
1920×1080 and played forwards then backwards until 24 s, H.264 at 30 fps (the messi5.jpg photo,
panned, when the media folder is absent). Prints a table; no timing is asserted anywhere.

    .venv/bin/python bench/bench_analyze.py [--seconds 24] [--clip PATH]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("GLOG_minloglevel", "2")

from tests.clips import make_clip  # noqa: E402
from worker.pipeline import analysis, decode, video  # noqa: E402

MEDIA = ROOT.parent / "shared" / "media" / "upper_body_thumbs_up_720p.mp4"
MESSI = Path("/usr/share/doc/opencv-doc/examples/data/messi5.jpg")


def source_frames() -> list[np.ndarray]:
    if MEDIA.is_file():
        info = video.probe(MEDIA)
        frames = [
            cv2.resize(f.rgb, (1920, 1080), interpolation=cv2.INTER_LINEAR)
            for f in decode.iter_frames(MEDIA, info, video.VideoParams(fps=30))
        ]
        return frames + frames[::-1]
    img = cv2.cvtColor(cv2.imread(str(MESSI)), cv2.COLOR_BGR2RGB)
    big = cv2.resize(img, (2100, 1310))
    return [big[(i % 60) : (i % 60) + 1080, 2 * (i % 60) : 2 * (i % 60) + 1920] for i in range(120)]


def build_clip(path: Path, seconds: float) -> Path:
    frames = source_frames()
    n = round(seconds * 30)
    return make_clip(path, fps=30, size=(1920, 1080), times_s=[i / 30 for i in range(n)],
                     frames=[frames[i % len(frames)] for i in range(n)])  # fmt: skip


def timed(fn) -> float:  # type: ignore[no-untyped-def]
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=24.0)
    ap.add_argument("--clip", type=Path, default=None)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bbt-bench-"))
    clip = args.clip or build_clip(tmp / "bench_1080p.mp4", args.seconds)
    info = video.probe(clip)
    dur = info.duration_s

    decode_s = timed(lambda: sum(1 for _ in decode.iter_frames(clip, info)))
    analysis.get_estimator("mediapipe")  # model creation is once per process: not timed
    seq_params = analysis.AnalysisParams(workers=1, backend_options=(("concurrent", False),))
    analysis.get_estimator("mediapipe", seq_params.backend_options)
    sequential = timed(lambda: analysis.analyze(clip, "right", seq_params))
    est = analysis.get_estimator("mediapipe")
    calls = getattr(est, "redetect_calls", lambda: 0)
    before_calls = calls()
    overlapped = timed(lambda: analysis.analyze(clip, "right"))
    redetect_calls = calls() - before_calls
    # Issue 10 off: no people detection or patient view, the previous hand search.
    old_hands = (("follow_hand", False), ("max_num_hands", 1), ("reacquire", False),
                 ("widen_lost", 1.0))  # fmt: skip
    before = analysis.AnalysisParams(people=False, max_hand_gap_frames=0, backend_options=old_hands)
    analysis.get_estimator("mediapipe", before.backend_options)
    no_people = timed(lambda: analysis.analyze(clip, "right", before))
    cli = timed(lambda: subprocess.run(
        [sys.executable, "-m", "app.cli", "analyze", str(clip), "--hand", "right", "--pitch", "0",
         "--out", str(tmp / "out")], check=True, capture_output=True))  # fmt: skip

    print(f"clip: {clip.name}  {info.width}×{info.height} {info.codec} {info.fps:.0f} fps, "
          f"{dur:.1f} s; {os.cpu_count()} cores\n")  # fmt: skip
    rows = [
        ("decode only (22 fps resampled RGB)", decode_s),
        ("analyze, sequential (1 thread)", sequential),
        ("analyze, people + patient view off (before)", no_people),
        ("analyze, decode-ahead + Pose‖Hands", overlapped),
        ("bbt analyze (CLI, incl. start-up, writing)", cli),
    ]
    print(f"{'stage':<44}{'seconds':>9}{'× decode':>10}{'s per s video':>15}")
    for name, secs in rows:
        print(f"{name:<44}{secs:>9.2f}{secs / decode_s:>10.2f}{secs / dur:>15.3f}")
    print(f"\nextra Hands calls of the re-detection after an off-forearm refusal (issue 10): "
          f"{redetect_calls}; load average {os.getloadavg()[0]:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
