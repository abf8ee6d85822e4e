"""Per-phase deviation: the paper's score (D / B, DESIGN §3.5) within one movement phase.

The overall score compares every frame with every healthy frame. Here a recording's grasp
frames are compared with the healthy grasp frames only, its transport frames with healthy
transport frames, and so on; B is the same leave-subject-out baseline, computed within the
phase. The overall score's definition does not change.

The healthy frames' phase labels come from the healthy recordings' own movement analysis
(``phase_labels`` of each member's cycles). The reference file stores them with each phase's
baseline (``reference.phases``), and ``scoring.phase_scores`` scores a recording against it;
``phase_deviation`` here is the same computation on plain arrays.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from worker.pipeline.movement.phases import PHASES

OUTSIDE = -1  # a frame outside every cycle


def phase_labels(times_s: np.ndarray, cycles: list[dict[str, Any]]) -> np.ndarray:
    """Which phase each frame is in.

    Args:
        times_s: (T,) seconds.
        cycles: movement.json's cycles (``start_s`` ... ``end_s``).

    Returns:
        (T,) int8: index into PHASES (0 reach .. 4 return), OUTSIDE (-1) between cycles.
    """
    t = np.asarray(times_s, dtype=float)
    out = np.full(len(t), OUTSIDE, dtype=np.int8)
    keys = ("start_s", "grasp_start_s", "grasp_end_s", "release_start_s", "release_end_s",
            "end_s")  # fmt: skip
    for c in cycles:
        for j in range(len(PHASES)):
            out[(t >= c[keys[j]]) & (t < c[keys[j + 1]])] = j
    return out


def phase_deviation(
    features: np.ndarray,
    labels: np.ndarray,
    healthy_features: np.ndarray,
    healthy_subject: np.ndarray,
    healthy_labels: np.ndarray,
    k: int = 15,
    min_frames: int = 20,
) -> dict[str, dict[str, float | int | None]]:
    """D / B within each phase.

    Args:
        features: (T, F) the recording's valid frames' features (``scoring.features``).
        labels: (T,) their phases (``phase_labels``).
        healthy_features: (N, F) the reference's healthy features; healthy_subject: (N,) int;
        healthy_labels: (N,) their phases.
        k: neighbours (the reference's k).
        min_frames: fewer recording frames than this in a phase: no score for it.

    Returns:
        {phase: {"score", "D", "B", "frames"}}; score, D and B are None where the phase has too
        few frames here, or too few healthy frames / subjects there.
    """
    from worker.pipeline.reference.knn import nn_index
    from worker.pipeline.reference.phases import phase_distances

    feats = np.asarray(features, dtype=float)
    hf = np.asarray(healthy_features, dtype=float)
    lso = phase_distances(hf, np.asarray(healthy_subject), np.asarray(healthy_labels), k)
    out: dict[str, dict[str, float | int | None]] = {}
    for j, phase in enumerate(PHASES):
        mine = feats[np.asarray(labels) == j]
        rows = np.asarray(healthy_labels) == j
        entry: dict[str, float | int | None] = {"score": None, "D": None, "B": None,
                                                "frames": len(mine)}  # fmt: skip
        out[phase] = entry
        # no B_p (NaN): one subject only, or too few frames of the others
        if len(mine) < min_frames or not np.isfinite(lso[rows]).all() or not rows.any():
            continue
        B = float(lso[rows].mean())
        D = float(nn_index(hf[rows]).kneighbors(mine, k)[0].mean(axis=1).mean())
        entry.update(score=round(D / B, 3), D=round(D, 3), B=round(B, 3))
    return out
