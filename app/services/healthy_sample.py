"""The healthy reference's angle distributions for the report's grey boxes.

A reference built here has its healthy-angle sample beside the file (``HEALTHY_ANGLES``), and
since issue 12 also inside it (``Reference.healthy_angle_sample``; ``reference_files.import_file``
writes it beside an imported file). A file written before that has none: the boxes then come
from its frame features: the four arm and trunk angles are stored unchanged in the features
(exact), the 14 finger angles only as principal components, so they are reconstructed from the
components the reference keeps (approximate; the page says so).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from app import report_figures
from app.models import ReferenceSet
from app.services import artifact_cache as cache
from app.services.reference_cache import load_reference
from worker.pipeline.errors import InvalidReferenceError
from worker.pipeline.kinematics import N_FINGER
from worker.pipeline.reference import HEALTHY_ANGLES, Reference, load_healthy_angles


@dataclass(frozen=True)
class HealthyBoxes:
    """The healthy percentiles and where they come from.

    Attributes:
        quantiles: (5, 18) percentiles (``report_figures.percentiles``), degrees.
        source: "sample" (the angle sample beside the file), "file" (the sample inside the
            reference file, when none is beside it; exact too) or "features" (a file without
            a sample: from its frame features, arm exact, fingers reconstructed).
        components: finger principal components the reference keeps (``features`` only).
        finger_variance: fraction of the finger angles' variance those components hold
            (``features`` only), e.g. 0.97.
    """

    quantiles: np.ndarray
    source: str
    components: int | None = None
    finger_variance: float | None = None


def angles_from_features(model: Reference) -> np.ndarray:
    """(N, 18) degrees, ``ANGLE_NAMES`` order, of every healthy frame of ``model``.

    Features are [finger PCs (n_components), shoulder, elbow, wrist, trunk] (``pca.project``):
    the arm columns are copied; fingers = pca_mean + PCs @ pca_components, exact only when
    every component is kept.
    """
    feats = np.asarray(model.healthy_features, dtype=float)
    comps = np.asarray(model.pca_components, dtype=float)  # (n_components, 14)
    n = comps.shape[0]
    if feats.ndim != 2 or feats.shape[1] != n + 4 or comps.shape[1] != N_FINGER:
        raise ValueError(f"features {feats.shape} do not match components {comps.shape}")
    fingers = np.asarray(model.pca_mean, dtype=float) + feats[:, :n] @ comps
    return np.concatenate([fingers, feats[:, n:]], axis=1)


@lru_cache(maxsize=4)
def _from_file(path: str, _mtime: float) -> HealthyBoxes | None:
    try:
        model = load_reference(path)
        sample = model.healthy_angle_sample
        if sample is not None and len(sample):
            return HealthyBoxes(report_figures.percentiles(np.asarray(sample)), "file")
        angles = angles_from_features(model)
    except (OSError, ValueError, InvalidReferenceError):
        return None
    if len(angles) == 0:
        return None
    ratio = np.asarray(model.explained_variance_ratio, dtype=float).ravel()
    kept = float(ratio.sum()) if ratio.size else None
    n = int(np.asarray(model.pca_components).shape[0])
    return HealthyBoxes(report_figures.percentiles(angles), "features", n, kept)


@lru_cache(maxsize=8)
def _from_sample(path: str, _mtime: float) -> HealthyBoxes | None:
    try:
        angles = load_healthy_angles(path)
    except (OSError, InvalidReferenceError):
        return None
    if len(angles) == 0:
        return None
    return HealthyBoxes(report_figures.percentiles(angles), "sample")


def _mtime(path: Path) -> float:
    try:
        return path.stat().st_mtime
    except OSError:
        return -1.0


def healthy_boxes(ref: ReferenceSet | None) -> HealthyBoxes | None:
    """The reference's healthy angle percentiles: from the sample beside its file, else the one
    inside it, else its file's features; None without a readable reference (once per file)."""
    p = cache.stored(ref.artifact_path) if ref is not None else None
    if p is None:
        return None
    sample = p.parent / HEALTHY_ANGLES
    if sample.is_file():
        boxes = _from_sample(str(sample), _mtime(sample))
        if boxes is not None:
            return boxes
    return _from_file(str(p), _mtime(p))
