"""The job queue: the one module that knows the task names, and the rows that make delivery
reliable. Enqueue after the rows a job reads are committed; broker and worker health for /healthz.

Delivery is at least once, and a recording's analysis runs under a lease:

* **Sending.** A recording is committed first (``queued``, no ``task_id``), then its task is sent
  and the row records the task id. When the broker is down the send fails quietly
  (:func:`enqueue_analysis` returns None): the upload is kept, the page says the analysis starts
  when the queue is back, and the sweeper sends it then.
* **The sweeper** (:func:`requeue_lost` + :func:`send_unsent`) runs in every worker process,
  every ``sweep_interval_s`` (``worker/tasks.py``). It claims rows with ``SELECT ... FOR UPDATE
  SKIP LOCKED`` (PostgreSQL), so several workers never send the same row twice; SQLite (the
  embedded default, one worker) ignores the lock.
* **The lease.** A task starting on a recording takes its lease (:func:`claim_analysis`: the
  row's ``task_id`` and ``heartbeat_at``); its worker's heartbeat renews it every few seconds
  (:func:`renew_leases`) and the task releases it at the end. A second message for the same
  recording (a redelivery, a resend) finds a live lease held by another task and is dropped.
* **A lost worker.** A running row whose lease and progress are older than
  ``worker_lost_after_s`` lost its worker: the page says "worker lost, will resume" and the
  sweeper sets it back to queued and sends it again (the job is idempotent).
* **Re-scoring** runs on its own ``rescore`` queue, so uploads never wait behind it, with pending
  markers (``job_markers``): one queued fan-out per reference, one queued score per
  (recording, reference); a fan-out marker is removed when its job starts, a score marker
  when its score is stored (or fails).
"""

from __future__ import annotations

import datetime as dt
import logging
from collections.abc import Iterable
from typing import Any

from kombu.exceptions import KombuError
from sqlalchemy import delete, func, or_, select, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.exc import InterfaceError, OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeoutError
from sqlalchemy.orm import Session

from app.config import get_settings
from app.models import JobMarker, Recording, Status, User, utcnow
from app.services import audit
from worker.celery_app import alive_workers, celery_app

log = logging.getLogger(__name__)

ANALYZE = "bbt.analyze_recording"
BUILD_REFERENCE = "bbt.build_reference"
SCORE = "bbt.score_recording"
RESCORE_ALL = "bbt.rescore_reference"

RESCORE_QUEUE = "rescore"
RUNNING = (Status.calibrating.value, Status.pose.value, Status.scoring.value)
# the broker is unreachable (kombu wraps connection errors in its OperationalError)
BROKER_ERRORS: tuple[type[BaseException], ...] = (KombuError, OSError)
# the database is unreachable or restarting: a job retries these with backoff
DB_OUTAGE_ERRORS: tuple[type[BaseException], ...] = (
    OperationalError,
    InterfaceError,
    PoolTimeoutError,
)
MARKER_TTL_S = 6 * 3600  # a marker whose message was lost stops blocking after this
SEND_GRACE_S = 10.0  # the sweeper leaves a row this long to the request that committed it


def _send(
    task: str, args: tuple[int, ...], queue: str = "default", task_id: str | None = None
) -> str:
    # no result backend round trip: nothing reads task results, and with Redis down it would
    # retry for ~20 s before failing
    result = celery_app.send_task(
        task,
        args=args,
        queue=get_settings().queue(queue),
        task_id=task_id,
        ignore_result=True,
    )
    return str(result.id)


def _rowcount(result: Any) -> int:
    return int(getattr(result, "rowcount", 0) or 0)


def analysis_queue() -> str:
    """The queue of the configured pose backend ("gpu" for a GPU model)."""
    from worker.pipeline.pose.base import backend_queue

    return backend_queue(get_settings().pose_backend)


def send_analysis(recording_id: int) -> str:
    """Send one recording's analysis (its row committed); returns the task id. Raises one of
    ``BROKER_ERRORS`` when the broker is unreachable."""
    return _send(ANALYZE, (recording_id,), analysis_queue())


def release_connection(session: Session) -> None:
    """Before a long upload streams: commit what the request's dependencies wrote and give the
    connection back to the pool (loaded rows stay readable, detached)."""
    session.commit()
    session.close()


def enqueue_upload(
    session: Session, *, user: User, recording: Recording, detail: str | None = None
) -> bool:
    """Audit and commit a new upload's row, then send its job; False when the broker is down
    (the row is kept and the workers' sweeper sends it when the broker is back)."""
    audit.record(session, user=user, action="upload", object_type="recording",
                 object_id=recording.id, detail=detail)  # fmt: skip
    session.commit()  # the row (and anything stored beside its video) exists before the job
    sent = enqueue_analysis(session, recording=recording) is not None
    session.commit()
    return sent


def enqueue_analysis(session: Session, *, recording: Recording) -> str | None:
    """Send the analysis of a recording whose row is committed and record the task id on it
    (the caller commits). Returns None when the broker is unreachable: the row stays unsent
    and the sweeper sends it when the broker is back."""
    try:
        recording.task_id = send_analysis(recording.id)
    except BROKER_ERRORS as exc:
        log.warning(
            "recording %s: broker unreachable (%s); it is sent when the broker is back",
            recording.id,
            type(exc).__name__,
        )
        recording.task_id = None
        return None
    return recording.task_id


def waiting_for_queue(recording: Recording) -> bool:
    """Queued but not sent yet (the broker was down): the sweeper sends it."""
    return recording.status == Status.queued.value and recording.task_id is None


# ---- leases ----------------------------------------------------------------------------------


def _lost_cutoff(now: dt.datetime, older_than_s: float | None = None) -> dt.datetime:
    s = get_settings().worker_lost_after_s if older_than_s is None else older_than_s
    return now - dt.timedelta(seconds=s)


def claim_analysis(
    session: Session, *, recording_id: int, task_id: str, retry: bool = False
) -> bool:
    """Take the recording's lease for ``task_id``; the caller commits. Refused (False) when the
    row is finished (a late copy of a message whose job completed: a re-run goes through the
    retry route, which sends a new task), while another execution holds a live lease (a copy
    redelivered while the job still runs), or when the row is gone. ``retry``: the task's own
    retry after an error, which takes over its own lease."""
    now = utcnow()
    free = or_(
        Recording.task_id.is_(None),
        Recording.heartbeat_at.is_(None),
        Recording.heartbeat_at < _lost_cutoff(now),
    )
    if retry:
        free = or_(free, Recording.task_id == task_id)
    finished = (Status.done.value, Status.failed.value)
    stmt = (
        update(Recording)
        .where(Recording.id == recording_id, Recording.status.not_in(finished), free)
        .values(task_id=task_id, heartbeat_at=now, updated_at=Recording.updated_at)
        .execution_options(synchronize_session=False)
    )
    return _rowcount(session.execute(stmt)) == 1


def renew_leases(session: Session, *, leases: dict[int, str]) -> None:
    """The worker's heartbeat: ``{recording_id: task_id}`` of the jobs it is running."""
    now = utcnow()
    for rid, tid in leases.items():
        session.execute(
            update(Recording)
            .where(Recording.id == rid, Recording.task_id == tid)
            .values(heartbeat_at=now, updated_at=Recording.updated_at)
            .execution_options(synchronize_session=False)
        )


def release_analysis(session: Session, *, recording_id: int, task_id: str) -> None:
    session.execute(
        update(Recording)
        .where(Recording.id == recording_id, Recording.task_id == task_id)
        .values(heartbeat_at=None, updated_at=Recording.updated_at)
        .execution_options(synchronize_session=False)
    )


def last_sign_of_life(recording: Recording) -> dt.datetime | None:
    """The later of the lease renewal and the last progress write (timezone-aware)."""
    times = [t for t in (recording.heartbeat_at, recording.updated_at) if t is not None]
    times = [t if t.tzinfo else t.replace(tzinfo=dt.UTC) for t in times]
    return max(times) if times else None


# ---- the sweeper -----------------------------------------------------------------------------


def requeue_lost(session: Session, *, older_than_s: float | None = None) -> list[int]:
    """Running recordings whose worker stopped renewing the lease (and writing progress) set
    back to queued and unsent, so :func:`send_unsent` sends them again; their ids. The caller
    commits. ``older_than_s=0`` takes every running row (the embedded worker's start)."""
    cutoff = _lost_cutoff(utcnow(), older_than_s)
    q = (
        select(Recording)
        .where(
            Recording.status.in_(RUNNING),
            func.coalesce(Recording.heartbeat_at, Recording.updated_at) < cutoff,
            Recording.updated_at < cutoff,
        )
        .order_by(Recording.id)
        .with_for_update(skip_locked=True)
    )
    rows = list(session.scalars(q))
    for rec in rows:
        rec.status, rec.stage, rec.progress = Status.queued.value, "requeued", 0.0
        rec.task_id = rec.heartbeat_at = None
    return [rec.id for rec in rows]


def send_unsent(session: Session, *, grace_s: float = SEND_GRACE_S, limit: int = 100) -> list[int]:
    """Send the analysis of queued recordings that have no task (the broker was down, or their
    worker was lost) and were not touched in the last ``grace_s``; their ids. Stops at the
    first broker error, keeping what was sent. The caller commits (row locks are held until
    then)."""
    cutoff = utcnow() - dt.timedelta(seconds=grace_s)
    q = (
        select(Recording)
        .where(
            Recording.status == Status.queued.value,
            Recording.task_id.is_(None),
            Recording.updated_at < cutoff,
        )
        .order_by(Recording.id)
        .limit(limit)
        .with_for_update(skip_locked=True)
    )
    sent: list[int] = []
    for rec in session.scalars(q):
        try:
            rec.task_id = send_analysis(rec.id)
        except BROKER_ERRORS as exc:
            log.info("sweeper: broker unreachable (%s); retrying later", type(exc).__name__)
            break
        sent.append(rec.id)
    return sent


# ---- references and scores -------------------------------------------------------------------


def enqueue_reference_build(*, reference_set_id: int) -> None:
    _send(BUILD_REFERENCE, (reference_set_id,))


def enqueue_scoring(*, recording_id: int, reference_set_id: int) -> None:
    """Score one recording (row committed) against one reference version in the background."""
    _send(SCORE, (recording_id, reference_set_id))


def rescore_marker(reference_set_id: int) -> str:
    return f"rescore:{reference_set_id}"


def score_marker(recording_id: int, reference_set_id: int) -> str:
    return f"score:{recording_id}:{reference_set_id}"


def claim_marker(session: Session, *, key: str, ttl_s: float = MARKER_TTL_S) -> bool:
    """Add the pending marker ``key``; False when it is already there (and younger than
    ``ttl_s``). The caller commits."""
    now = utcnow()
    session.execute(
        delete(JobMarker).where(
            JobMarker.key == key, JobMarker.created_at < now - dt.timedelta(seconds=ttl_s)
        )
    )
    dialect = session.get_bind().dialect.name
    insert: Any = postgresql.insert if dialect == "postgresql" else sqlite.insert
    stmt = insert(JobMarker).values(key=key, created_at=now).on_conflict_do_nothing()
    return session.execute(stmt.returning(JobMarker.key)).scalar() is not None


def clear_markers(session: Session, *, keys: Iterable[str]) -> None:
    keys = list(keys)
    if keys:
        session.execute(delete(JobMarker).where(JobMarker.key.in_(keys)))


def enqueue_rescore(*, reference_set_id: int) -> bool:
    """Queue the re-score of every analysed recording against a reference, unless one is
    already queued (its marker); True when sent."""
    from app.db import session_scope

    key = rescore_marker(reference_set_id)
    with session_scope() as s:
        if not claim_marker(s, key=key):
            log.info("reference %s: a re-score is already queued", reference_set_id)
            return False
        s.commit()
        try:
            _send(RESCORE_ALL, (reference_set_id,), RESCORE_QUEUE)
        except BaseException:
            clear_markers(s, keys=[key])
            s.commit()
            raise
    return True


def fan_out_rescore(session: Session, *, reference_set_id: int, recording_ids: list[int]) -> int:
    """The re-score fan-out: one scoring job per recording that has none queued for this
    reference yet, on the rescore queue; returns how many were sent. Commits its markers."""
    claimed = [
        rid
        for rid in recording_ids
        if claim_marker(session, key=score_marker(rid, reference_set_id))
    ]
    session.commit()
    for i, rid in enumerate(claimed):
        try:
            _send(SCORE, (rid, reference_set_id), RESCORE_QUEUE)
        except BaseException:
            clear_markers(session, keys=(score_marker(r, reference_set_id) for r in claimed[i:]))
            session.commit()
            raise
    return len(claimed)


# ---- health ----------------------------------------------------------------------------------


def broker_state() -> dict[str, Any]:
    s = get_settings()
    kind = "filesystem" if s.embedded_broker else s.celery_broker_url.split(":", 1)[0]
    try:
        with celery_app.connection_for_write() as conn:
            conn.ensure_connection(max_retries=1, timeout=2)
        return {"ok": True, "transport": kind}
    except Exception as exc:
        return {"ok": False, "transport": kind, "error": type(exc).__name__}


def worker_state() -> dict[str, Any]:
    try:
        names = alive_workers(timeout_s=1.0)
    except Exception as exc:
        return {"ok": False, "count": 0, "error": type(exc).__name__}
    return {"ok": bool(names), "count": len(names), "names": names}
