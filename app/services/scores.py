"""Scoring a recording against a healthy reference version, and storing the result as a row;
what a re-score against a newly activated reference has left to do.

A real (non-synthetic) recording is never scored against a synthetic reference.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import Select, func, select
from sqlalchemy.orm import Session

from app import storage
from app.models import JobMarker, Recording, ReferenceSet, RefStatus, Score, Status, utcnow
from app.services.reference_cache import load_reference
from worker.pipeline import artifacts, scoring


def active_reference(session: Session) -> ReferenceSet | None:
    """The reference version patients are scored against now (at most one is active)."""
    return session.scalar(select(ReferenceSet).where(ReferenceSet.status == RefStatus.active.value))


def _scorable() -> Select[int]:
    return select(Recording.id).where(
        Recording.visit_id.is_not(None),
        Recording.status == Status.done.value,
        Recording.artifact_dir.is_not(None),
    )


def scorable_recording_ids(session: Session) -> list[int]:
    """Patient recordings that have an analysis to score."""
    return list(session.scalars(_scorable()))


def may_score(recording: Recording, reference: ReferenceSet) -> bool:
    """Generated data never stands in for healthy people in a real recording's score."""
    return recording.synthetic or not reference.synthetic


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


def phases_column(result: scoring.ScoreResult) -> dict[str, Any]:
    """``Score.phases``: {"phases": {phase: {score, percentile, healthy_band, reason, ...}},
    "reason": why there are none ("" when computed)}, as strict JSON (PostgreSQL refuses NaN)."""
    d = result.as_dict()
    return dict(artifacts.finite_json({"phases": d["phases"], "reason": d["phases_reason"]}))


def score(session: Session, *, recording: Recording, reference: ReferenceSet) -> str:
    """Score ``recording`` against ``reference`` and store it (replacing an earlier score of
    the pair; not committed). Writes ``umap-<version>.npz`` beside the analysis.

    Returns:
        "scored", "unscorable" (stored with its reason) or "skipped" (not analysed, the
        reference has no file yet, or a real recording and a synthetic reference; nothing
        stored).
    """
    if recording.artifact_dir is None or not reference.artifact_path:
        return "skipped"
    if not may_score(recording, reference):
        return "skipped"
    folder = storage.media_path(recording.artifact_dir)
    # score_folder recomputes the angles with the reference's filter settings when they
    # differ, and scores each movement phase from the folder's movement.json (issue 13)
    result = scoring.score_folder(folder, load_reference(reference.artifact_path))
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
    # the row's name (what the clinic sees; an app build names its file the same)
    row.reference_version = reference.version
    row.scorable = bool(result.scorable)
    row.reason = result.reason
    row.ratio = _finite(result.score)
    row.distance_d = _finite(result.D)
    row.baseline_b = _finite(result.B)
    row.percentile = _finite(result.percentile)
    row.frames_used = int(result.frames_used) if result.frames_used is not None else None
    row.phases = phases_column(result)
    row.umap_path = storage.stored_path(umap_file) if umap_file.exists() else None
    row.created_at = utcnow()
    return "scored" if result.scorable else "unscorable"


# ---- re-scoring after an activation ---------------------------------------------------------


IN_FLIGHT_S = 60.0  # a re-score that stored a score (or was activated) this recently is running


@dataclass(frozen=True)
class RescoreProgress:
    """How far the re-score of every analysed patient recording against a reference is."""

    version: str
    done: int  # recordings with a score (or a reason they cannot be scored) against it
    total: int  # analysed patient recordings it may score
    queued: bool  # re-score jobs for it are waiting or running (``in_flight``)

    @property
    def fraction(self) -> float:
        return self.done / self.total if self.total else 1.0

    @property
    def running(self) -> bool:
        return self.queued and self.done < self.total


def in_flight(session: Session, *, reference: ReferenceSet) -> bool:
    """Re-score jobs against ``reference`` are waiting or running.

    Waiting jobs hold pending markers (``app.services.jobs``: the fan-out's, one per queued
    recording). A job removes its marker when it starts, so the last one running leaves none:
    a score stored (or the reference activated) in the last ``IN_FLIGHT_S`` counts as running.
    """
    from app.services.jobs import rescore_marker, score_marker

    pattern = score_marker(0, reference.id).replace(":0:", ":%:", 1)
    q = select(JobMarker.key).where(
        (JobMarker.key == rescore_marker(reference.id)) | JobMarker.key.like(pattern)
    )
    if session.scalar(q.limit(1)) is not None:
        return True
    latest = session.scalar(
        select(func.max(Score.created_at)).where(Score.reference_set_id == reference.id)
    )
    times = [t if t.tzinfo else t.replace(tzinfo=dt.UTC) for t in (latest, reference.activated_at)
             if t is not None]  # fmt: skip
    return any(utcnow() - t < dt.timedelta(seconds=IN_FLIGHT_S) for t in times)


def _patient_recordings(reference: ReferenceSet) -> Select[int]:
    """The recordings a re-score against ``reference`` scores."""
    ids = _scorable()
    if reference.synthetic:  # real recordings are never scored against it
        ids = ids.where(Recording.synthetic.is_(True))
    return ids


def rescore_progress(session: Session, *, reference: ReferenceSet) -> RescoreProgress:
    """Scored / scorable patient recordings for ``reference`` and whether jobs are running."""
    ids = _patient_recordings(reference)
    total = session.scalar(select(func.count()).select_from(ids.subquery()))
    done = session.scalar(
        select(func.count(Score.id)).where(
            Score.reference_set_id == reference.id, Score.recording_id.in_(ids)
        )
    )
    queued = in_flight(session, reference=reference)
    return RescoreProgress(reference.version, int(done or 0), int(total or 0), queued)


def rescoring_against(session: Session, *, recording: Recording) -> str | None:
    """The version of the active reference this recording is being re-scored against (it has
    no score against it yet and the re-score is in flight); None otherwise. For the score
    card's "being re-scored against R002" line."""
    ref = active_reference(session)
    if (
        ref is None
        or not ref.artifact_path
        or recording.visit_id is None
        or recording.status != Status.done.value
        or recording.artifact_dir is None
        or not may_score(recording, ref)
        or any(s.reference_set_id == ref.id for s in recording.scores)
    ):
        return None
    return ref.version if in_flight(session, reference=ref) else None
