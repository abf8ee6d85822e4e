"""The baseline B (paper §3.2, DESIGN §3.5): each healthy frame's mean distance to its k
nearest healthy frames of *other subjects*, averaged over all healthy frames.

Leaving the frame's own subject out matters: adjacent frames of one video are near-duplicates,
so without it B would measure only the within-video spread and every score would be inflated.
"""

from __future__ import annotations

import math

import numpy as np

from worker.pipeline.errors import ReferenceBuildError
from worker.pipeline.reference.knn import nn_index
from worker.pipeline.reference.model import Progress


def leave_subject_out_distances(
    features: np.ndarray, subject: np.ndarray, k: int, progress: Progress | None = None
) -> np.ndarray:
    """Each frame's mean Euclidean distance to its k nearest frames of *other* subjects.

    Exact, without one index per subject over all frames: subjects are split into about √S
    groups; a frame's candidates are its k nearest frames outside its group (one index per
    group) plus its k nearest frames inside its group but of other subjects (one small index
    per subject); the k smallest of the union are the k nearest of other subjects.

    Args:
        features: (N, F) feature vectors.
        subject: (N,) int subject code of each frame.
        k: neighbours.
        progress: called as progress("baseline", fraction).

    Returns:
        (N,) mean distance, same units as ``features``.

    Raises:
        ReferenceBuildError: fewer than 2 subjects, or fewer than k frames of other subjects.
    """
    features = np.asarray(features, dtype=float)
    subject = np.asarray(subject)
    codes = np.unique(subject)
    if len(codes) < 2:
        raise ReferenceBuildError("Leave-subject-out needs healthy recordings of ≥ 2 subjects.")
    n_groups = max(2, round(math.sqrt(len(codes))))
    group_of = {c: i % n_groups for i, c in enumerate(codes)}
    frame_group = np.array([group_of[s] for s in subject]) if len(subject) else np.array([])
    out = np.full(len(features), np.nan)
    for g in range(n_groups):
        inside = frame_group == g
        outside_rows = np.flatnonzero(~inside)
        cand_d: list[np.ndarray] = []
        cand_rows = np.flatnonzero(inside)
        if outside_rows.size:
            kk = min(k, outside_rows.size)
            d_out, _ = nn_index(features[outside_rows]).kneighbors(features[cand_rows], kk)
            cand_d.append(d_out)
        d_in = np.full((cand_rows.size, k), np.inf)
        group_subjects = [c for c in codes if group_of[c] == g]
        for s in group_subjects:
            own = cand_rows[subject[cand_rows] == s]
            others = cand_rows[subject[cand_rows] != s]
            if others.size == 0 or own.size == 0:
                continue
            kk = min(k, others.size)
            d, _ = nn_index(features[others]).kneighbors(features[own], kk)
            d_in[np.searchsorted(cand_rows, own), :kk] = d
        cand_d.append(d_in)
        allc = np.concatenate(cand_d, axis=1)
        allc.sort(axis=1)
        near = allc[:, :k]
        if not np.isfinite(near).all():
            raise ReferenceBuildError(
                f"Fewer than k = {k} healthy frames of other subjects: add healthy recordings."
            )
        out[cand_rows] = near.mean(axis=1)
        if progress:
            progress("baseline", (g + 1) / n_groups)
    return out


def healthy_baseline(
    distance: np.ndarray, recording: np.ndarray, n_recordings: int
) -> tuple[float, np.ndarray]:
    """B and each healthy recording's own score, from the leave-subject-out distances.

    Args:
        distance: (N,) each healthy frame's leave-subject-out mean k-NN distance, degrees.
        recording: (N,) int, the recording (0..n_recordings-1) of each frame.
        n_recordings: recordings in the reference.

    Returns:
        B (degrees; the mean over all frames, so long recordings weigh more) and
        (n_recordings,) each recording's mean frame distance / B — the healthy distribution a
        new score's percentile is taken in.
    """
    B = float(distance.mean())
    scores = np.array([distance[recording == i].mean() / B for i in range(n_recordings)])
    return B, scores
