"""Movement analysis cost and accuracy on synthetic 60 s recordings (SYNTHETIC DATA).

    .venv/bin/python bench/bench_movement.py [--seeds 2]

Prints one row per condition: mean analysis time (``movement.analyse_pose`` only, the part
``write_analysis`` adds), transports found / true, share within ±1, median |phase boundary
error| in frames, median SPARC of completed cycles.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from worker.pipeline import movement, synth
from worker.pipeline.movement import BOUNDARIES


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args()
    print(f"{'condition':<26}{'ms':>7}{'found/true':>14}{'±1':>6}{'|err| fr':>10}{'SPARC':>8}")
    for condition in ["healthy", *synth.CONDITIONS]:
        ms, found, true, errs, sparcs = [], 0, 0, [], []
        hits = []
        for seed in range(args.seeds):
            rec = synth.synthetic_recording(900 + seed, seed, condition, 1.0, args.seconds)
            t0 = time.perf_counter()
            res = movement.analyse_pose(rec.pose, rec.pitch_deg)
            ms.append(1000 * (time.perf_counter() - t0))
            found += res.transports
            true += rec.truth["transports"]
            hits.append(abs(res.transports - rec.truth["transports"]) <= 1)
            sparcs += [c["sparc"] for c in res.cycles if c["completed"]]
            for c in rec.truth["cycles"]:
                if c["inside"] and res.cycles:
                    d = min(res.cycles, key=lambda x: abs(x["grasp_end_s"] - c["grasp_end_s"]))
                    errs += [abs(d[b] - c[b]) * synth.FPS for b in BOUNDARIES]
        print(f"{condition:<26}{np.mean(ms):>7.0f}{f'{found}/{true}':>14}{np.mean(hits):>6.0%}"
              f"{np.median(errs):>10.2f}{np.median(sparcs):>8.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
