"""Celery tasks: take ids, delegate to ``worker.jobs``, handle only retries and status."""

from __future__ import annotations

import logging

from worker import jobs
from worker.celery_app import celery_app

log = logging.getLogger(__name__)


@celery_app.task(name="bbt.analyze_recording", acks_late=True)
def analyze_recording(recording_id: int) -> str:
    return jobs.run_analysis(recording_id)


@celery_app.task(name="bbt.build_reference", acks_late=True)
def build_reference(reference_set_id: int) -> str:
    return jobs.run_reference_build(reference_set_id)


@celery_app.task(name="bbt.score_recording", acks_late=True)
def score_recording(recording_id: int, reference_set_id: int) -> str:
    return jobs.run_scoring(recording_id, reference_set_id)


@celery_app.task(name="bbt.rescore_reference", acks_late=True)
def rescore_reference(reference_set_id: int) -> int:
    """Queue one scoring job per analysed patient recording."""
    ids = jobs.scorable_recording_ids()
    for rid in ids:
        score_recording.delay(rid, reference_set_id)
    return len(ids)
