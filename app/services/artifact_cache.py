"""Artifact files read once per change: analysis folders, score coordinates, a reference's
healthy sample.

The pipeline owns the file formats (``worker.pipeline.artifacts``); this module only wraps its
readers in small caches keyed by path and modification time, so repeated page views stay cheap,
and turns a missing or unreadable file into None (the page then shows no figure).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from app.models import ReferenceSet
from app.services.reference_cache import load_reference
from app.storage import media_path
from worker.pipeline import artifacts
from worker.pipeline.artifacts import AngleTable
from worker.pipeline.errors import InvalidReferenceError
from worker.pipeline.reference import HEALTHY_ANGLES, load_healthy_angles

HEALTHY_POINTS = 2500  # healthy UMAP points drawn under a recording's frames
UNREADABLE = (OSError, ValueError, IndexError)  # IndexError: a truncated CSV row


def _mtime(p: Path) -> float:
    try:
        return p.stat().st_mtime
    except OSError:
        return -1.0


@lru_cache(maxsize=256)
def _angles(folder: str, _mtime: float) -> AngleTable | None:
    try:
        return artifacts.read_angles(folder)
    except UNREADABLE:
        return None


def angle_table(folder: Path | None) -> AngleTable | None:
    """The analysis folder's angles.csv (see ``artifacts.read_angles``), or None."""
    if folder is None:
        return None
    return _angles(str(folder), _mtime(folder / artifacts.ANGLES_CSV))


@lru_cache(maxsize=64)
def _summary(folder: str, _mtime: float) -> dict[str, Any] | None:
    try:
        return artifacts.read_summary(folder)
    except UNREADABLE:
        return None


def summary(folder: Path | None) -> dict[str, Any] | None:
    """The analysis folder's summary.json, or None. Shared between callers: do not modify."""
    if folder is None:
        return None
    return _summary(str(folder), _mtime(folder / artifacts.SUMMARY_JSON))


@lru_cache(maxsize=512)
def _npz(path: str, _mtime: float, key: str) -> np.ndarray | None:
    try:
        with np.load(path) as z:
            return np.asarray(z[key])
    except (OSError, KeyError, ValueError):
        return None


def npz_array(path: Path | None, key: str) -> np.ndarray | None:
    """One array of an .npz file (e.g. a score's ``umap`` coordinates (n, 2)), or None."""
    if path is None:
        return None
    return _npz(str(path), _mtime(path), key)


def stored(rel: str | None) -> Path | None:
    """The absolute path of a path stored in a row, None for an empty one."""
    return media_path(rel) if rel else None


@lru_cache(maxsize=4)
def _healthy_umap(path: str, _mtime: float) -> np.ndarray | None:
    try:
        ref = load_reference(path)
    except (OSError, ValueError, InvalidReferenceError):
        return None
    xy = np.asarray(ref.healthy_umap, dtype=np.float32)
    if len(xy) > HEALTHY_POINTS:  # a fixed subsample, so every page draws the same points
        xy = xy[np.random.default_rng(0).choice(len(xy), HEALTHY_POINTS, replace=False)]
    return xy


def healthy_umap(ref: ReferenceSet | None) -> np.ndarray | None:
    """The healthy frames' UMAP coordinates (≤ HEALTHY_POINTS, 2) of a built reference."""
    p = stored(ref.artifact_path) if ref is not None else None
    if p is None:
        return None
    return _healthy_umap(str(p), _mtime(p))


@lru_cache(maxsize=4)
def _healthy_angles(path: str, _mtime: float) -> np.ndarray | None:
    try:
        return load_healthy_angles(path)
    except (OSError, InvalidReferenceError):
        return None


def healthy_angles(ref: ReferenceSet | None) -> np.ndarray | None:
    """The healthy set's sample of valid-frame angles (N, 18) degrees of a built reference
    (``HEALTHY_ANGLES``, beside the reference file)."""
    p = stored(ref.artifact_path) if ref is not None else None
    if p is None:
        return None
    sample = p.parent / HEALTHY_ANGLES
    return _healthy_angles(str(sample), _mtime(sample))


def healthy_scores(ref: ReferenceSet) -> np.ndarray | None:
    """The healthy recordings' leave-subject-out scores (N,) of a built reference."""
    p = stored(ref.artifact_path)
    if p is None:
        return None
    try:
        model = load_reference(p)
    except (OSError, ValueError, InvalidReferenceError):
        return None
    return np.asarray(model.healthy_scores, dtype=float).ravel()
