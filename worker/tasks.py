"""Celery tasks: take ids, delegate to ``worker.jobs``, handle only retries, leases and status.

The task names are the contract with ``app.services.jobs``, which sends them by name; the
Python names end in ``_task`` so they are not mistaken for the pipeline functions.

* **Database outages.** Every task retries on a database error (a restart, a dropped
  connection, an exhausted pool) with exponential backoff up to a minute, instead of being
  acknowledged with its row stuck mid-way; the job runs again from the start (idempotent).
* **Leases.** The analysis takes its recording's lease first (a second copy of the message
  finds it held and is dropped); this process's heartbeat renews it while the job runs.
* **The sweeper.** A thread in every worker process, every ``sweep_interval_s``: running rows
  whose lease went stale (their worker was lost) go back to queued, and queued rows with no
  task (sent while the broker was down) are sent. Safe with several workers: rows are claimed
  with ``FOR UPDATE SKIP LOCKED``; on the embedded default (SQLite) there is one worker.
"""

from __future__ import annotations

import logging
import threading
import uuid
from typing import Any

from celery import Task, signals

from app.config import get_settings
from app.db import session_scope
from app.services import jobs as queue
from app.services.jobs import ANALYZE, BUILD_REFERENCE, DB_OUTAGE_ERRORS, RESCORE_ALL, SCORE
from worker import jobs
from worker.celery_app import celery_app, on_heartbeat

log = logging.getLogger(__name__)

# retry on database outages: 1, 2, 4 ... 60 s (jittered), about 15 minutes in all; a job still
# failing then is left running without a lease, so the sweeper sends it again later
DB_RETRY = {
    "autoretry_for": DB_OUTAGE_ERRORS,
    "retry_backoff": 1,
    "retry_backoff_max": 60,
    "retry_jitter": True,
    "max_retries": 20,
}

_leases: dict[int, str] = {}  # recording id -> task id, of the analyses running in this process
_leases_lock = threading.Lock()


def _task_id(task: Task) -> str:
    return str(task.request.id or f"direct-{uuid.uuid4()}")  # called directly (tests): no id


@celery_app.task(bind=True, name=ANALYZE, acks_late=True, **DB_RETRY)
def analyze_task(self: Task, recording_id: int) -> str:
    task_id = _task_id(self)
    with session_scope() as s:
        claimed = queue.claim_analysis(
            s, recording_id=recording_id, task_id=task_id, retry=bool(self.request.retries)
        )
        s.commit()
    if not claimed:
        log.info("recording %s: finished, running elsewhere or gone; copy dropped", recording_id)
        return "skipped"
    with _leases_lock:
        _leases[recording_id] = task_id
    try:
        outcome = jobs.run_analysis(recording_id)
    finally:
        with _leases_lock:
            _leases.pop(recording_id, None)
    with session_scope() as s:
        queue.release_analysis(s, recording_id=recording_id, task_id=task_id)
        s.commit()
    return outcome


@celery_app.task(name=BUILD_REFERENCE, acks_late=True, **DB_RETRY)
def build_reference_task(reference_set_id: int) -> str:
    return jobs.run_reference_build(reference_set_id)


@celery_app.task(name=SCORE, acks_late=True, **DB_RETRY)
def score_task(recording_id: int, reference_set_id: int) -> str:
    # The marker stays while the score is computed, so the page can say "being re-scored"
    # until the new score is stored; a click meanwhile is the same work and is deduplicated.
    try:
        return jobs.run_scoring(recording_id, reference_set_id)
    finally:
        with session_scope() as s:
            queue.clear_markers(s, keys=[queue.score_marker(recording_id, reference_set_id)])
            s.commit()


@celery_app.task(name=RESCORE_ALL, acks_late=True, **DB_RETRY)
def rescore_all_task(reference_set_id: int) -> int:
    """Queue one scoring job per analysed patient recording that has none queued yet."""
    with session_scope() as s:
        queue.clear_markers(s, keys=[queue.rescore_marker(reference_set_id)])
        s.commit()
    ids = jobs.scorable_recording_ids()
    with session_scope() as s:
        return queue.fan_out_rescore(s, reference_set_id=reference_set_id, recording_ids=ids)


@on_heartbeat
def renew_leases() -> None:
    with _leases_lock:
        leases = dict(_leases)
    if leases:
        with session_scope() as s:
            queue.renew_leases(s, leases=leases)
            s.commit()


def sweep(*, first: bool = False) -> tuple[list[int], list[int]]:
    """One pass of the sweeper: (recordings requeued after a lost worker, recordings sent).
    ``first``: the embedded worker's start, where every running row is an orphan."""
    with session_scope() as s:
        lost = queue.requeue_lost(s, older_than_s=0 if first else None)
        s.commit()
        if lost:
            log.warning("requeued %d recording(s) whose worker was lost: %s", len(lost), lost)
        sent = queue.send_unsent(s, grace_s=0 if first else queue.SEND_GRACE_S)
        s.commit()
    if sent:
        log.warning("sent %d recording(s) that had no task: %s", len(sent), sent)
    return lost, sent


def _sweeper_loop(stop: threading.Event) -> None:
    interval = get_settings().sweep_interval_s
    while not stop.wait(interval):
        try:
            sweep()
        except Exception as exc:  # database or broker down: try again next time
            log.warning("sweeper: %s: %s", type(exc).__name__, exc)


_stop = threading.Event()


@signals.worker_ready.connect
def _start_sweeper(sender: Any = None, **_: Any) -> None:
    if get_settings().embedded_broker:
        # The filesystem transport has no redelivery: a job whose worker died mid-run is gone
        # from the queue. The embedded default runs one worker, so at its start every recording
        # still marked as running is an orphan; send it again now (the job is idempotent).
        try:
            sweep(first=True)
        except Exception:
            log.exception("sweeper: the first pass failed")
    _stop.clear()
    threading.Thread(target=_sweeper_loop, args=(_stop,), name="bbt-sweeper", daemon=True).start()


@signals.worker_shutdown.connect
def _stop_sweeper(**_: Any) -> None:
    _stop.set()
