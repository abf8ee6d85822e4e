"""The frame feature (paper §3.2): PCA of the 14 finger angles, then
[n_components finger PCs, shoulder, elbow, wrist, trunk] — 13 values in degrees, unscaled."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from worker.pipeline.kinematics import N_ANGLES, N_FINGER


class FingerPCA(NamedTuple):
    """A fitted finger PCA.

    Attributes:
        mean: (14,) degrees.
        components: (n_components, 14) unit rows, sign fixed (largest |loading| positive).
        explained_variance: (n_components,) deg².
        explained_variance_ratio: (n_components,) share of the total finger variance.
    """

    mean: np.ndarray
    components: np.ndarray
    explained_variance: np.ndarray
    explained_variance_ratio: np.ndarray


def fit_pca(finger: np.ndarray, n_components: int) -> FingerPCA:
    """PCA of finger angles by SVD.

    Args:
        finger: (N, 14) degrees, finite.
        n_components: components kept.

    Returns:
        The fit; the sign of each component is deterministic so that a rebuild from the same
        frames gives the same features.
    """
    finger = np.asarray(finger, dtype=float)
    if finger.ndim != 2 or finger.shape[1] != N_FINGER:
        raise ValueError(f"finger must be (N, {N_FINGER}), got {finger.shape}")
    mean = finger.mean(axis=0)
    _, s, vt = np.linalg.svd(finger - mean, full_matrices=False)
    comps = vt[:n_components]
    signs = np.sign(comps[np.arange(len(comps)), np.abs(comps).argmax(axis=1)])
    comps = comps * signs[:, None]
    var = s**2 / max(len(finger) - 1, 1)
    total = var.sum()
    ratio = var[:n_components] / total if total > 0 else np.zeros(n_components)
    return FingerPCA(mean, comps, var[:n_components], ratio)


def project(values_18: np.ndarray, pca_mean: np.ndarray, pca_components: np.ndarray) -> np.ndarray:
    """Frame features from angles.

    Args:
        values_18: (T, 18) angles in degrees, ``kinematics.ANGLE_NAMES`` order.
        pca_mean: (14,) degrees; pca_components: (n_components, 14).

    Returns:
        (T, n_components + 4) degrees: the finger PCs, then the 4 arm angles unchanged.

    Raises:
        ValueError: ``values_18`` is not (T, 18).
    """
    values_18 = np.asarray(values_18, dtype=float)
    if values_18.ndim != 2 or values_18.shape[1] != N_ANGLES:
        raise ValueError(f"angles must be (T, {N_ANGLES}), got {values_18.shape}")
    pcs = (values_18[:, :N_FINGER] - pca_mean) @ pca_components.T
    return np.concatenate([pcs, values_18[:, N_FINGER:]], axis=1)
