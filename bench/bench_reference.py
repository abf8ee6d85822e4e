"""Benchmark: build a synthetic healthy reference and score one recording against it.

    .venv/bin/python bench/bench_reference.py [--recordings 100] [--seconds 60]

Prints a table: generation, PCA + features, leave-subject-out baseline, UMAP fit, total build,
save/load, and the warm time to score one 1,320-frame recording (k-NN distance + UMAP
placement). Targets (2-core machine): build ≤ 2 min, score ≤ 1 s. SYNTHETIC DATA.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / "var" / "numba-cache"))


_COLD = """
import time
t0 = time.perf_counter()
from worker.pipeline import reference, scoring, synth
table = synth.synthetic_recording(2, 1, duration_s=60.0).table()
t1 = time.perf_counter()
scoring.score_recording(table, reference.load_reference(PATH))
print(time.perf_counter() - t1 + (t1 - t0))
"""


def _cold_score(path: Path) -> float:
    """Seconds for a new process to import, load ``path`` and score one recording."""
    import subprocess

    code = _COLD.replace("PATH", repr(str(path)))
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    return float(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recordings", type=int, default=100, help="healthy recordings (1 each)")
    ap.add_argument("--seconds", type=float, default=60.0, help="seconds per recording")
    ap.add_argument("--repeats", type=int, default=5, help="warm scoring repeats")
    args = ap.parse_args()

    import numpy as np

    from worker.pipeline import reference, scoring, synth

    rows: list[tuple[str, str]] = []
    t0 = time.perf_counter()
    recs = [
        synth.synthetic_recording(1, i, duration_s=args.seconds) for i in range(args.recordings)
    ]
    members = [
        (reference.MemberRecording(r.subject.subject_id, r.recording_id, True), r.table())
        for r in recs
    ]
    frames = sum(int(r.angles.valid.sum()) for r in recs)
    rows.append(("generate synthetic recordings", f"{time.perf_counter() - t0:.1f} s"))

    stages: dict[str, float] = {}
    last = [time.perf_counter(), "features"]

    def progress(stage: str, frac: float) -> None:
        now = time.perf_counter()
        if stage != last[1]:
            stages[str(last[1])] = stages.get(str(last[1]), 0.0) + now - float(last[0])
            last[0], last[1] = now, stage

    t0 = time.perf_counter()
    ref = reference.build_reference(members, progress=progress, version="bench")
    build = time.perf_counter() - t0
    rows.append(("  PCA + features", f"{stages.get('features', 0):.1f} s"))
    rows.append(("  leave-subject-out baseline B", f"{stages.get('baseline', 0):.1f} s"))
    rows.append((f"  UMAP fit ({ref.umap_fit_rows.size} frames)", f"{stages.get('umap', 0):.1f} s"))
    rows.append(("build total (target ≤ 120 s)", f"{build:.1f} s"))

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.bbtref"
        t0 = time.perf_counter()
        reference.save_reference(ref, path)
        t_save = time.perf_counter() - t0
        size = path.stat().st_size
        t0 = time.perf_counter()
        ref = reference.load_reference(path)
        t_load = time.perf_counter() - t0
        cold = _cold_score(path)
    rows.append((f"save ({size / 1e6:.1f} MB)", f"{t_save:.2f} s"))
    rows.append(("load + verify hash", f"{t_load:.2f} s"))
    rows.append(("fresh process: import + load + first score (JIT)", f"{cold:.1f} s"))

    t0 = time.perf_counter()
    scoring.warm_up(ref)
    rows.append(("warm-up (indexes, JIT), once per process", f"{time.perf_counter() - t0:.1f} s"))
    probe = synth.synthetic_recording(2, 0, duration_s=60.0).table()
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        res = scoring.score_recording(probe, ref)
        times.append(time.perf_counter() - t0)
    rows.append(
        (f"score one {len(probe.valid)}-frame recording, warm (target ≤ 1 s)",
         f"{np.median(times):.3f} s")
    )  # fmt: skip

    print(f"BBT Vision reference benchmark — SYNTHETIC data, {platform.processor() or 'cpu'}, "
          f"{os.cpu_count()} cores")  # fmt: skip
    print(f"{args.recordings} recordings x {args.seconds:g} s = {frames} valid healthy frames, "
          f"{len(ref.subjects)} subjects; B = {ref.B:.2f}; held-out healthy score "
          f"{res.score:.3f}")  # fmt: skip
    width = max(len(r[0]) for r in rows)
    print(f"{'step':<{width}}  time")
    print(f"{'-' * width}  --------")
    for name, value in rows:
        print(f"{name:<{width}}  {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
