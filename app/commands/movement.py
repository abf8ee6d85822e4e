"""``bbt movement ANALYSIS_DIR``: transfer cycles, phases and the block count of one analysis.

Prints JSON: transports (completed transports = the video's block count), attempts, reason
(why nothing was counted), method, camera_moving, median cycle measures and ``cycles`` (per
cycle: phase boundaries in seconds, phase durations, peak speed, path length, clearance,
SPARC, log dimensionless jerk). Re-analyses from keypoints.npz (and the calibration in
summary.json) and rewrites the folder's movement.json; ``--no-write`` leaves it alone.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("movement", help="transfer cycles, phases and block count of an analysis")
    p.add_argument("analysis_dir", type=Path, help="folder written by bbt analyze or bbt synth")
    p.add_argument("--no-write", action="store_true", help="do not rewrite movement.json")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from worker.pipeline import movement
    from worker.pipeline.artifacts import KEYPOINTS_NPZ, finite_json, read_pose, read_summary

    folder: Path = args.analysis_dir
    if not (folder / KEYPOINTS_NPZ).is_file():
        raise FileNotFoundError(f"No analysis folder (keypoints.npz) at {folder}.")
    summary = read_summary(folder)
    cal = summary.get("calibration") or {}
    applied = cal.get("calibrated", cal.get("pitch_deg") is not None)
    pitch = cal.get("pitch_deg") if applied else None
    result = movement.analyse_pose(read_pose(folder), pitch, cal.get("roll_deg") or 0.0, cal)
    if not args.no_write:
        movement.write_movement(folder, result)
    out = result.as_dict()
    out["synthetic_recording"] = bool(summary.get("synthetic", False))
    print(json.dumps(finite_json(out), indent=2, allow_nan=False))
    return 0
