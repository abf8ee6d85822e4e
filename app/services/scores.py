"""Scoring a recording against a healthy reference version, and storing the result as a row."""

from __future__ import annotations

import math

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app import storage
from app.models import Recording, ReferenceSet, RefStatus, Score, Status, utcnow
from app.services.reference_cache import load_reference
from worker.pipeline import artifacts, scoring


def active_reference(session: Session) -> ReferenceSet | None:
    """The reference version patients are scored against now (at most one is active)."""
    return session.scalar(select(ReferenceSet).where(ReferenceSet.status == RefStatus.active.value))


def scorable_recording_ids(session: Session) -> list[int]:
    """Patient recordings that have an analysis to score."""
    q = select(Recording.id).where(
        Recording.visit_id.is_not(None),
        Recording.status == Status.done.value,
        Recording.artifact_dir.is_not(None),
    )
    return list(session.scalars(q))


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


def score(session: Session, *, recording: Recording, reference: ReferenceSet) -> str:
    """Score ``recording`` against ``reference`` and store it (replacing an earlier score of
    the pair; not committed). Writes ``umap-<version>.npz`` beside the analysis.

    Returns:
        "scored", "unscorable" (stored with its reason) or "skipped" (not analysed, or the
        reference has no file yet; nothing stored).
    """
    if recording.artifact_dir is None or not reference.artifact_path:
        return "skipped"
    folder = storage.media_path(recording.artifact_dir)
    result = scoring.score_recording(
        artifacts.read_angles(folder), load_reference(reference.artifact_path)
    )
    umap_file = folder / f"umap-{reference.version}.npz"
    if result.scorable and result.umap is not None:
        np.savez_compressed(
            umap_file,
            umap=np.asarray(result.umap, dtype=np.float32),
            frame_index=np.asarray(result.frame_index),
        )
    row = session.scalar(
        select(Score).where(
            Score.recording_id == recording.id, Score.reference_set_id == reference.id
        )
    )
    if row is None:
        row = Score(recording_id=recording.id, reference_set_id=reference.id)
        session.add(row)
    row.reference_version = str(result.reference_version or reference.version)
    row.scorable = bool(result.scorable)
    row.reason = result.reason
    row.ratio = _finite(result.score)
    row.distance_d = _finite(result.D)
    row.baseline_b = _finite(result.B)
    row.percentile = _finite(result.percentile)
    row.frames_used = int(result.frames_used) if result.frames_used is not None else None
    row.umap_path = storage.stored_path(umap_file) if umap_file.exists() else None
    row.created_at = utcnow()
    return "scored" if result.scorable else "unscorable"
