"""Celery tasks: take ids, delegate to ``worker.jobs``, handle only retries and status.

The task names are the contract with ``app.services.jobs``, which sends them by name; the
Python names end in ``_task`` so they are not mistaken for the pipeline functions.
"""

from __future__ import annotations

import logging
from typing import Any

from celery import signals

from app.config import get_settings
from app.services.jobs import ANALYZE, BUILD_REFERENCE, RESCORE_ALL, SCORE
from worker import jobs
from worker.celery_app import celery_app

log = logging.getLogger(__name__)


@celery_app.task(name=ANALYZE, acks_late=True)
def analyze_task(recording_id: int) -> str:
    return jobs.run_analysis(recording_id)


@celery_app.task(name=BUILD_REFERENCE, acks_late=True)
def build_reference_task(reference_set_id: int) -> str:
    return jobs.run_reference_build(reference_set_id)


@celery_app.task(name=SCORE, acks_late=True)
def score_task(recording_id: int, reference_set_id: int) -> str:
    return jobs.run_scoring(recording_id, reference_set_id)


@celery_app.task(name=RESCORE_ALL, acks_late=True)
def rescore_all_task(reference_set_id: int) -> int:
    """Queue one scoring job per analysed patient recording."""
    ids = jobs.scorable_recording_ids()
    for rid in ids:
        score_task.delay(rid, reference_set_id)
    return len(ids)


@signals.worker_ready.connect
def _requeue_orphans(sender: Any = None, **_: Any) -> None:
    if get_settings().embedded_broker:
        # The filesystem transport has no redelivery: a job whose worker died mid-run is gone
        # from the queue. The embedded default runs one worker, so at its start any recording
        # still marked as running is an orphan; send it again (the job is idempotent).
        jobs.requeue_orphans()
