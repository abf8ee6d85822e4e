"""Stage 5b, scoring one recording against a healthy reference (DESIGN §3.5, paper Table 2).

For each valid frame: its 13-value feature through the reference's PCA, then the mean Euclidean
distance to its k = 15 nearest healthy frames. D = the mean over the recording's valid frames;
score = D / B, B the reference's leave-subject-out baseline (healthy ≈ 1, larger = further from
healthy movement); percentile = where the score falls among the healthy recordings' own
leave-subject-out scores. UMAP coordinates place each frame against the reference's fixed
embedding (``worker.pipeline.embedding``), so they are comparable across visits scored against
one version.

A reference stores the filter settings its members' angles were computed with
(``Reference.filtering``); a recording is scored only with the same settings.
``score_recording`` refuses (not scorable, with the reason) when they differ; ``score_folder``
recomputes the recording's angles from its stored keypoints with the reference's settings.
An old reference without settings was built from unfiltered angles (``filtering.UNFILTERED``).

Per-phase scores (issue 13): with the recording's phases known (its movement.json) and a
reference that stores its healthy frames' phases, each phase p also gets D_p / B_p — the
recording's valid frames of phase p against the healthy frames of phase p only, B_p the same
leave-subject-out baseline restricted to phase p (``reference.phases``). The overall score is
computed exactly as before, whatever the phases.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from worker.pipeline import embedding
from worker.pipeline.artifacts import AngleTable
from worker.pipeline.filtering import FilterParams, settings_of
from worker.pipeline.kinematics import N_ANGLES
from worker.pipeline.movement.phases import PHASES
from worker.pipeline.reference import Reference, project, read_phase_labels

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ScoreResult:
    """The deviation score of one recording.

    Attributes:
        scorable: False when the recording has too few valid frames; then score, D and
            percentile are None and ``reason`` says why.
        reason: "" when scorable, else one plain sentence.
        score: D / B (dimensionless), or None.
        D: mean over valid frames of the mean distance to the k nearest healthy frames
            (feature units: degrees), or None.
        B: the reference's baseline (degrees).
        percentile: 0-100, share of healthy recordings whose own score is below this one
            (ties count half), or None.
        frames_used: valid frames scored.
        reference_version: the version scored against.
        umap: (frames_used, 2) UMAP coordinates of the frames used.
        frame_index: (frames_used,) frame numbers (rows of the angle table) of those frames.
        frame_distance: (frames_used,) each frame's mean k-NN distance, degrees.
        frames_total: rows in the angle table.
        synthetic_reference: the reference was built from synthetic data.
        phases: {phase: PhaseScore dict} for every phase of ``movement.PHASES``: "score"
            (D_p / B_p), "D", "B", "percentile" (among the healthy members' own per-phase
            scores), "frames_used", "healthy_band" ({min, median, max} of those healthy
            scores, or None) and "reason" ("" when scored, else why not; score etc. None).
        phases_reason: "" when per-phase scores were computed, else why none were (the
            reference was built before phases existed, the recording has no movement
            analysis, ...); each phase's "reason" then says the same.
    """

    scorable: bool
    reason: str
    score: float | None
    D: float | None
    B: float
    percentile: float | None
    frames_used: int
    reference_version: str
    umap: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    frame_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    frame_distance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    frames_total: int = 0
    synthetic_reference: bool = False
    phases: dict[str, dict[str, Any]] = field(default_factory=dict)
    phases_reason: str = ""

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dict without the per-frame arrays."""
        return {
            "scorable": self.scorable,
            "reason": self.reason,
            "score": _r(self.score, 4),
            "D": _r(self.D, 4),
            "B": _r(self.B, 4),
            "percentile": _r(self.percentile, 1),
            "frames_used": self.frames_used,
            "frames_total": self.frames_total,
            "reference_version": self.reference_version,
            "synthetic_reference": self.synthetic_reference,
            "phases": {p: dict(v) for p, v in self.phases.items()},
            "phases_reason": self.phases_reason,
        }


def _r(x: float | None, nd: int) -> float | None:
    return None if x is None else round(float(x), nd)


def features(values_18: np.ndarray, ref: Reference) -> np.ndarray:
    """Frame features: [finger PCs, shoulder, elbow, wrist, trunk].

    Args:
        values_18: (T, 18) angles in degrees, ANGLE_NAMES order.
        ref: supplies pca_mean (14,) and pca_components (n_components, 14).

    Returns:
        (T, n_components + 4) degrees, unscaled — (T, 13) with the default 9 PCs.
    """
    return project(values_18, ref.pca_mean, ref.pca_components)


def knn_distance(feats: np.ndarray, ref: Reference) -> np.ndarray:
    """(T, F) features -> (T,) mean Euclidean distance to the k nearest healthy frames."""
    feats = np.asarray(feats, dtype=float)
    if len(feats) == 0:
        return np.zeros(0)
    k = min(ref.params.k, ref.n_frames)
    dist, _ = ref.knn_index().kneighbors(feats, k)
    return np.asarray(dist.mean(axis=1))


def percentile_of(score: float, healthy_scores: np.ndarray) -> float:
    """Percent of healthy scores below ``score``, ties counted half (0-100)."""
    h = np.asarray(healthy_scores, dtype=float)
    if h.size == 0:
        return math.nan
    return float(100.0 * ((h < score).sum() + 0.5 * (h == score).sum()) / h.size)


def umap_coordinates(feats: np.ndarray, ref: Reference) -> np.ndarray:
    """Place frames in the reference's fixed UMAP embedding (``embedding.transform``).

    Args:
        feats: (T, F) features, degrees.
        ref: the reference (its UMAP training frames, coordinates, a, b, n_neighbors, seed).

    Returns:
        (T, 2) float UMAP coordinates.
    """
    return embedding.transform(
        feats,
        train_embedding=ref.healthy_umap,
        index=ref.umap_index(),
        ab=ref.umap_ab,
        n_neighbors=ref.params.umap_neighbors,
        seed=ref.params.seed,
    )


def settings_mismatch(recording: FilterParams, ref: Reference) -> str:
    """Why a recording filtered with ``recording`` may not be scored against ``ref``: one plain
    sentence, or "" when it may."""
    want = ref.filtering_params()
    if recording == want:
        return ""
    if ref.filtering is None:
        return (
            f"Reference {ref.version} was built before filter settings were stored (from "
            f"unfiltered angles), but this recording's angles are filtered ({recording.method}). "
            "Rebuild the reference from its members, or re-score from the analysis folder."
        )
    diff = sorted(k for k, v in want.as_dict().items() if recording.as_dict()[k] != v)
    return (
        f"Reference {ref.version} was built with other filter settings ({', '.join(diff)} "
        "differ), so its frames are not comparable with this recording's. Re-score from the "
        "analysis folder (angles are recomputed) or rebuild the reference."
    )


def _no_phase(reason: str, frames: int = 0) -> dict[str, Any]:
    return {"score": None, "D": None, "B": None, "percentile": None, "frames_used": frames,
            "healthy_band": None, "reason": reason}  # fmt: skip


def _all_phases(reason: str) -> dict[str, dict[str, Any]]:
    return {p: _no_phase(reason) for p in PHASES}


def phase_scores(
    feats: np.ndarray, labels: np.ndarray | None, ref: Reference
) -> tuple[dict[str, dict[str, Any]], str]:
    """Per-phase deviation D_p / B_p of a recording's valid frames.

    Args:
        feats: (T, F) the valid frames' features (``features``), degrees.
        labels: (T,) their phase codes (``reference.PHASE_CODES``, -1 = none), or None when
            the recording has no movement analysis.
        ref: the reference; its ``healthy_phase`` labels and B_p (``phase_baselines``).

    Returns:
        ({phase: entry}, reason): entries as ``ScoreResult.phases``; reason "" when per-phase
        scores were computed at all. A phase with fewer than ``ref.params.min_valid_frames``
        of the recording's frames, or without a healthy baseline, has score None and a reason.
    """
    if not ref.has_phases:
        why = (f"Not available: reference {ref.version} was built before movement phases "
               "existed; rebuild it to get per-phase scores.")  # fmt: skip
        return _all_phases(why), why
    if labels is None:
        why = ("Not available: this recording has no movement analysis (movement.json); "
               "re-analyse it to get per-phase scores.")  # fmt: skip
        return _all_phases(why), why
    labels = np.asarray(labels)
    if not (labels >= 0).any():
        why = "Not available: no transfer cycle was found in this recording."
        return _all_phases(why), why
    need = ref.params.min_valid_frames
    out: dict[str, dict[str, Any]] = {}
    for j, (name, base) in enumerate(ref.phase_baselines().items()):
        mine = feats[labels == j]
        if len(mine) < need:
            why = f"Only {len(mine)} tracked {name} frames; at least {need} are needed."
            out[name] = _no_phase(why, len(mine))
            continue
        if base.B is None:
            why = f"The reference has too few healthy {name} frames ({base.frames}) of 2+ subjects."
            out[name] = _no_phase(why, len(mine))
            continue
        k = min(ref.params.k, base.frames)
        D = float(ref.phase_index(j).kneighbors(mine, k)[0].mean(axis=1).mean())
        score = D / base.B
        band = base.as_dict()["healthy_scores"]
        pct = percentile_of(score, base.healthy_scores) if base.healthy_scores.size else None
        out[name] = {"score": round(score, 4), "D": round(D, 4), "B": round(base.B, 4),
                     "percentile": _r(pct, 1), "frames_used": len(mine),
                     "healthy_band": band, "reason": ""}  # fmt: skip
    return out, ""


def score_recording(
    table: AngleTable,
    ref: Reference,
    filtering: FilterParams | None = None,
    phases: np.ndarray | None = None,
) -> ScoreResult:
    """Score one recording's angles against ``ref``.

    Args:
        table: angles.csv read back; values (T, 18) degrees, valid (T,) bool.
        ref: a healthy reference version.
        filtering: the filter settings ``table`` was computed with
            (``filtering.settings_of(summary)``); None = the current defaults.
        phases: (T,) int8 phase code of each row (``reference.read_phase_labels`` of the
            analysis folder), or None (no movement analysis): only for ``ScoreResult.phases``;
            the overall score never depends on it.

    Returns:
        ScoreResult; not scorable (never a number) with fewer than
        ``ref.params.min_valid_frames`` valid frames, or when the reference was built with
        other filter settings (``settings_mismatch``).
    """
    values = np.asarray(table.values, dtype=float)
    if values.ndim != 2 or values.shape[1] != N_ANGLES:
        raise ValueError(f"angles must be (T, {N_ANGLES}), got {values.shape}")
    refused = settings_mismatch(filtering or FilterParams(), ref)
    if refused:
        return _not_scorable(refused, 0, len(values), ref)
    ok = np.asarray(table.valid, dtype=bool) & np.isfinite(values).all(axis=1)
    used = np.flatnonzero(ok)
    need = ref.params.min_valid_frames
    if used.size < need:
        reason = (
            f"Only {used.size} of {len(values)} frames have the tested hand and arm fully "
            f"tracked; at least {need} are needed for a score. Re-record with the hand and "
            "arm in view."
        )
        return _not_scorable(reason, int(used.size), len(values), ref)
    feats = features(values[used], ref)
    dist = knn_distance(feats, ref)
    D = float(dist.mean())
    score = D / ref.B
    coords = umap_coordinates(feats, ref)
    log.info("scored %d frames: D=%.3f B=%.3f score=%.3f", used.size, D, ref.B, score)
    if phases is not None and len(phases) != len(values):
        raise ValueError(f"phases must be ({len(values)},), got {np.shape(phases)}")
    by_phase, phases_reason = phase_scores(
        feats, None if phases is None else np.asarray(phases)[used], ref
    )
    return ScoreResult(
        scorable=True,
        reason="",
        score=score,
        D=D,
        percentile=percentile_of(score, ref.healthy_scores),
        frames_used=int(used.size),
        umap=coords,
        frame_index=used,
        frame_distance=dist,
        B=ref.B,
        reference_version=ref.version,
        frames_total=len(values),
        synthetic_reference=ref.synthetic,
        phases=by_phase,
        phases_reason=phases_reason,
    )


def _not_scorable(reason: str, used: int, total: int, ref: Reference) -> ScoreResult:
    return ScoreResult(
        scorable=False,
        reason=reason,
        score=None,
        D=None,
        percentile=None,
        frames_used=used,
        B=ref.B,
        reference_version=ref.version,
        frames_total=total,
        synthetic_reference=ref.synthetic,
        phases=_all_phases(f"Not available: {reason}"),
        phases_reason=f"Not available: {reason}",
    )


def score_folder(folder: str | Path, ref: Reference) -> ScoreResult:
    """Score an analysis folder against ``ref``, with the reference's filter settings, per
    phase too when the folder has a movement.json.

    When the folder's angles were computed with other settings (summary.json "filtering";
    none = unfiltered, written before filtering existed), they are recomputed from its
    keypoints.npz and calibration with ``ref``'s settings; angles.csv is left as it is.
    Without keypoints the recording is refused (``settings_mismatch``).
    """
    from worker.pipeline import artifacts
    from worker.pipeline.kinematics import KinematicsParams, compute_angles

    folder = Path(folder)
    summary = artifacts.read_summary(folder)
    have = settings_of(summary)
    if not settings_mismatch(have, ref) or not (folder / artifacts.KEYPOINTS_NPZ).is_file():
        table = artifacts.read_angles(folder)
        return score_recording(table, ref, have, read_phase_labels(folder, table.times_s))
    cal = summary.get("calibration") or {}
    pitch = cal.get("pitch_deg") if cal.get("calibrated") else None
    params = KinematicsParams(filtering=ref.filtering_params())
    angles = compute_angles(artifacts.read_pose(folder), pitch, cal.get("roll_deg") or 0.0, params)
    log.info("re-filtered %s with reference %s's settings", folder, ref.version)
    table = AngleTable(angles.times_s, angles.values, angles.valid)
    return score_recording(table, ref, params.filtering, read_phase_labels(folder, table.times_s))


def warm_up(ref: Reference) -> None:
    """Build the k-NN indexes and JIT-compile UMAP's layout code (seconds, once per process)."""
    ref.knn_index()
    # A handful of training frames: enough to compile every numba function the layout uses.
    umap_coordinates(ref.healthy_features[ref.umap_fit_rows[: ref.params.umap_neighbors + 2]], ref)
