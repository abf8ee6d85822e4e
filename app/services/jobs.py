"""The web side of the job queue: the one module that knows the task names. Enqueue after the
rows a job reads are committed; broker and worker health for /healthz."""

from __future__ import annotations

import logging
from typing import Any

from sqlalchemy.orm import Session

from app.config import get_settings
from app.models import Recording
from worker.celery_app import alive_workers, celery_app

log = logging.getLogger(__name__)

ANALYZE = "bbt.analyze_recording"
BUILD_REFERENCE = "bbt.build_reference"
SCORE = "bbt.score_recording"
RESCORE_ALL = "bbt.rescore_reference"


def _send(task: str, args: tuple[int, ...], queue: str = "default") -> str:
    result = celery_app.send_task(task, args=args, queue=get_settings().queue(queue))
    return str(result.id)


def analysis_queue() -> str:
    """The queue of the configured pose backend ("gpu" for a GPU model)."""
    from worker.pipeline.pose.base import backend_queue

    return backend_queue(get_settings().pose_backend)


def send_analysis(recording_id: int) -> str:
    """Send one recording's analysis (its row committed); returns the task id."""
    return _send(ANALYZE, (recording_id,), analysis_queue())


def enqueue_analysis(session: Session, *, recording: Recording) -> str:
    """Send the analysis job for a recording whose row is already committed."""
    recording.task_id = send_analysis(recording.id)
    return recording.task_id


def enqueue_reference_build(*, reference_set_id: int) -> None:
    _send(BUILD_REFERENCE, (reference_set_id,))


def enqueue_rescore(*, reference_set_id: int) -> None:
    _send(RESCORE_ALL, (reference_set_id,))


def enqueue_scoring(*, recording_id: int, reference_set_id: int) -> None:
    """Score one recording (row committed) against one reference version in the background."""
    _send(SCORE, (recording_id, reference_set_id))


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
