"""File exports: the report's per-visit table as CSV, a recording's angles as an OpenSim .mot.

Pure text builders; the routes send the strings.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from worker.pipeline.kinematics import ANGLE_NAMES
from worker.pipeline.movement import PHASES

# then the movement measures (``report_movement.measures``): blocks the video counted, median
# cycle time (s) and SPARC, the deviation score per phase, the median duration per phase (s)
REPORT_COLUMNS = (
    "visit_date", "fma_ue", "recording_id", "hand", "side", "blocks", "status", "score",
    "score_change", "change_vs_noise", "reference", "transports", "cycle_s", "sparc",
    *(f"score_{p}" for p in PHASES), *(f"{p}_s" for p in PHASES),
)  # fmt: skip


def report_csv(rows: Iterable[Mapping[str, Any]]) -> str:
    """The per-visit table (one row per recording) as CSV text with ``REPORT_COLUMNS``."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=REPORT_COLUMNS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in REPORT_COLUMNS})
    return buf.getvalue()


def _num(v: float) -> str:
    return "nan" if not np.isfinite(v) else f"{v:.4f}"


def mot(
    times_s: np.ndarray,
    values: np.ndarray,
    valid: np.ndarray,
    *,
    name: str = "angles",
    columns: Sequence[str] = ANGLE_NAMES,
) -> str:
    """An OpenSim motion (.mot) text of the valid frames: time then the angles, in degrees.

    Args:
        times_s: (T,) seconds; values: (T, 18) degrees in ``columns`` order; valid: (T,) bool.
            Frames not tracked (valid False) are left out: OpenSim cannot read gaps, and the
            time column keeps their real times.
        name: the first header line (the motion's name).

    Returns:
        Tab-separated text: ``name``, ``version=1``, ``nRows``, ``nColumns`` (time included),
        ``inDegrees=yes``, ``endheader``, the column names, then one line per frame.
    """
    times_s = np.asarray(times_s, dtype=float)
    values = np.asarray(values, dtype=float)
    valid = np.asarray(valid, dtype=bool)
    if values.shape != (len(times_s), len(columns)) or valid.shape != times_s.shape:
        raise ValueError(
            f"expected times (T,), values (T, {len(columns)}), valid (T,); got "
            f"{times_s.shape}, {values.shape}, {valid.shape}"
        )
    t, v = times_s[valid], values[valid]
    lines = [
        name,
        "version=1",
        f"nRows={len(t)}",
        f"nColumns={len(columns) + 1}",
        "inDegrees=yes",
        "",
        "BBT Vision joint angles: unsigned 3D angles between adjacent segments, 0 = straight.",
        "Only frames where the tested hand and arm were tracked are listed.",
        "endheader",
        "\t".join(("time", *columns)),
    ]
    for ti, row in zip(t, v, strict=True):
        lines.append("\t".join((f"{ti:.4f}", *(_num(x) for x in row))))
    return "\n".join(lines) + "\n"
