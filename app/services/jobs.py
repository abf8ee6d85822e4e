"""The web side of the job queue: enqueue after commit, broker and worker health."""

from __future__ import annotations

import logging
from typing import Any

from sqlalchemy.orm import Session

from app.config import get_settings
from app.models import Recording

log = logging.getLogger(__name__)


def enqueue_analysis(session: Session, *, recording: Recording) -> str:
    """Send the analysis job for a recording whose row is already committed."""
    from worker.tasks import analyze_recording

    s = get_settings()
    queue = s.queue("gpu") if s.pose_backend in ("sam3d_body",) else s.queue("default")
    result = analyze_recording.apply_async(args=(recording.id,), queue=queue)
    recording.task_id = result.id
    return str(result.id)


def enqueue_reference_build(*, reference_set_id: int) -> None:
    from worker.tasks import build_reference

    build_reference.apply_async(args=(reference_set_id,), queue=get_settings().queue("default"))


def enqueue_rescore(*, reference_set_id: int) -> None:
    from worker.tasks import rescore_reference

    rescore_reference.apply_async(args=(reference_set_id,), queue=get_settings().queue("default"))


def enqueue_scoring(*, recording_id: int, reference_set_id: int) -> None:
    """Score one recording (row committed) against one reference version in the background."""
    from worker.tasks import score_recording

    score_recording.apply_async(
        args=(recording_id, reference_set_id), queue=get_settings().queue("default")
    )


def broker_state() -> dict[str, Any]:
    from worker.celery_app import celery_app

    s = get_settings()
    kind = "filesystem" if s.embedded_broker else s.celery_broker_url.split(":", 1)[0]
    try:
        with celery_app.connection_for_write() as conn:
            conn.ensure_connection(max_retries=1, timeout=2)
        return {"ok": True, "transport": kind}
    except Exception as exc:
        return {"ok": False, "transport": kind, "error": type(exc).__name__}


def worker_state() -> dict[str, Any]:
    from worker.celery_app import alive_workers

    try:
        names = alive_workers(timeout_s=1.0)
    except Exception as exc:
        return {"ok": False, "count": 0, "error": type(exc).__name__}
    return {"ok": bool(names), "count": len(names), "names": names}
