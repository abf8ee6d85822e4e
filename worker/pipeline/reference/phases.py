"""Movement phases in the reference: per-frame labels and the per-phase baselines B_p.

Issue 13 (paper §5): the deviation score can be computed within one movement phase, grasp
frames against healthy grasp frames, transport against transport. The reference stores, for
each healthy frame, its phase (``healthy_phase``: int8 index into ``PHASES``, ``NONE`` = -1
outside every cycle or where the member had no movement analysis) and its leave-subject-out
mean distance to the k nearest healthy frames *of the same phase* (``healthy_phase_distance``,
NaN where not computable). B_p is the mean of that distance over the phase's healthy frames:
the overall B's definition (DESIGN §3.5) restricted to one phase.

A member's labels come from its movement.json: each cycle's boundary times mapped onto its
angle table's rows (``movement.phase_scores.phase_labels``). A reference built before phases
existed has neither array; per-phase scores are then "not available".
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from worker.pipeline.errors import ReferenceBuildError
from worker.pipeline.movement.phase_scores import OUTSIDE, phase_labels
from worker.pipeline.movement.phases import PHASES
from worker.pipeline.reference.baseline import leave_subject_out_distances

log = logging.getLogger(__name__)

NONE = OUTSIDE  # -1: outside every cycle, or the phase is unknown
PHASE_CODES = {name: j for j, name in enumerate(PHASES)}  # reach 0 .. return 4


def labels_from_movement(times_s: np.ndarray, movement: dict | None) -> np.ndarray:
    """Each angle-table row's phase from a movement.json dict.

    Args:
        times_s: (T,) seconds, the angle table's times.
        movement: ``movement.read_movement`` output, or None (no movement analysis).

    Returns:
        (T,) int8 phase codes (``PHASE_CODES``), NONE outside cycles; all NONE without
        movement or cycles.
    """
    t = np.asarray(times_s, dtype=float)
    cycles = (movement or {}).get("cycles") or []
    try:
        return phase_labels(t, cycles)
    except (KeyError, TypeError) as exc:  # a movement.json of another schema
        log.warning("movement.json cycles unreadable (%s): no phase labels", exc)
        return np.full(len(t), NONE, dtype=np.int8)


def read_phase_labels(folder: str | Path, times_s: np.ndarray) -> np.ndarray | None:
    """The phase of each angle-table row of an analysis folder, from its movement.json.

    Args:
        folder: the analysis folder; times_s: (T,) its angle table's times, seconds.

    Returns:
        (T,) int8 codes, or None when the folder has no readable movement.json.
    """
    path = Path(folder) / "movement.json"
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        log.warning("%s unreadable (%s): no phase labels", path, exc)
        return None
    return labels_from_movement(times_s, data if isinstance(data, dict) else None)


def phase_distances(
    features: np.ndarray, subject: np.ndarray, labels: np.ndarray, k: int
) -> np.ndarray:
    """Each healthy frame's leave-subject-out mean distance within its own phase.

    Args:
        features: (N, F) healthy features, degrees; subject: (N,) int subject codes;
        labels: (N,) int8 phase codes; k: neighbours.

    Returns:
        (N,) degrees; NaN for NONE frames and for phases with fewer than 2 subjects or fewer
        than k frames of other subjects (no B_p for them).
    """
    feats = np.asarray(features, dtype=float)
    out = np.full(len(feats), np.nan)
    for j in range(len(PHASES)):
        rows = np.flatnonzero(np.asarray(labels) == j)
        if rows.size <= k:
            continue
        try:
            out[rows] = leave_subject_out_distances(feats[rows], np.asarray(subject)[rows], k)
        except ReferenceBuildError:  # one subject only, or too few frames of the others
            log.info("reference: no baseline for phase %s (%d frames)", PHASES[j], rows.size)
    return out


@dataclass(frozen=True)
class PhaseBaseline:
    """One phase of a reference.

    Attributes:
        phase: its name; B: mean leave-subject-out distance within the phase (degrees), None
            when not computable; frames: healthy frames in the phase; subjects: how many
            subjects they come from.
        healthy_scores: (R_p,) per-phase score of each member with at least ``min_frames``
            frames in the phase (its mean phase distance / B) — the healthy band.
    """

    phase: str
    B: float | None
    frames: int
    subjects: int
    healthy_scores: np.ndarray

    def as_dict(self) -> dict[str, object]:
        h = self.healthy_scores
        band = (
            {"min": round(float(h.min()), 4), "median": round(float(np.median(h)), 4),
             "max": round(float(h.max()), 4)}
            if h.size else None
        )  # fmt: skip
        return {"B": None if self.B is None else round(self.B, 4), "frames": self.frames,
                "subjects": self.subjects, "healthy_scores": band}  # fmt: skip


def phase_baselines(
    labels: np.ndarray,
    distance: np.ndarray,
    subject: np.ndarray,
    recording: np.ndarray,
    min_frames: int,
) -> dict[str, PhaseBaseline]:
    """B_p and the members' per-phase scores, from a reference's stored arrays.

    Args:
        labels: (N,) ``healthy_phase``; distance: (N,) ``healthy_phase_distance``;
        subject, recording: (N,) the reference's ``healthy_subject`` / ``healthy_recording``;
        min_frames: a member with fewer frames in a phase gets no score for it.
    """
    out: dict[str, PhaseBaseline] = {}
    for j, name in enumerate(PHASES):
        rows = (np.asarray(labels) == j) & np.isfinite(distance)
        n_all = int((np.asarray(labels) == j).sum())
        if not rows.any():
            out[name] = PhaseBaseline(name, None, n_all, 0, np.zeros(0))
            continue
        B = float(distance[rows].mean())
        rec = np.asarray(recording)[rows]
        scores = [
            float(distance[rows][rec == r].mean() / B)
            for r in np.unique(rec)
            if (rec == r).sum() >= min_frames
        ]
        n_subj = int(np.unique(np.asarray(subject)[rows]).size)
        out[name] = PhaseBaseline(name, B, n_all, n_subj, np.array(scores))
    return out
