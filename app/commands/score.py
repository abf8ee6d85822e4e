"""``bbt score ANALYSIS_DIR --reference REF``: the deviation score of one analysed recording.

Prints JSON: scorable, reason, score (D / B), D, B, percentile among the healthy recordings,
frames used, reference version, and ``phases``: per movement phase (reach, grasp, transport,
release, return) its own score D_p / B_p, D, B, percentile, frames used, healthy band, or the
reason it has none (``phases_reason`` when none has: e.g. a reference built before phases).
``--umap FILE`` also writes the per-frame UMAP coordinates and distances as CSV. A recording
with too few tracked frames prints scorable false and exits 0.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("score", help="score an analysis folder against a healthy reference")
    p.add_argument("analysis_dir", type=Path, help="folder written by bbt analyze or bbt synth")
    p.add_argument("--reference", required=True, type=Path, help="reference file")
    p.add_argument("--umap", type=Path, default=None, help="write per-frame UMAP CSV here")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from worker.pipeline.artifacts import SUMMARY_JSON, read_angles, read_summary
    from worker.pipeline.reference import load_reference
    from worker.pipeline.scoring import score_folder

    if not args.analysis_dir.is_dir():
        raise FileNotFoundError(f"No analysis folder at {args.analysis_dir}.")
    ref = load_reference(args.reference)
    table = read_angles(args.analysis_dir)
    result = score_folder(args.analysis_dir, ref)  # recomputes angles with the ref's filter
    out = result.as_dict()
    if (args.analysis_dir / SUMMARY_JSON).is_file():
        out["synthetic_recording"] = bool(read_summary(args.analysis_dir).get("synthetic", False))
    if args.umap is not None:
        with args.umap.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(("frame", "time_s", "umap_x", "umap_y", "knn_distance"))
            for i, (x, y), d in zip(
                result.frame_index, result.umap, result.frame_distance, strict=True
            ):
                w.writerow((int(i), f"{table.times_s[i]:.4f}", f"{x:.4f}", f"{y:.4f}",
                            f"{d:.4f}"))  # fmt: skip
        out["umap_csv"] = str(args.umap)
    print(json.dumps(out, indent=2))
    return 0
