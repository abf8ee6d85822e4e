"""What a recording's job is doing, as the recording page and its status poll show it:
stage labels, progress, and whether it is stale (queued too long, or its worker lost)."""

from __future__ import annotations

from app.config import get_settings
from app.models import Recording, Status, utcnow
from app.services.jobs import RUNNING, last_sign_of_life, waiting_for_queue

STALE_AFTER_S = 15 * 60


def is_stale(recording: Recording) -> bool:
    """Not finished and not moving; the page offers a retry. Running: its worker stopped
    renewing the lease and writing progress for ``worker_lost_after_s`` (the worker was lost;
    the sweeper sends the job again). Queued: untouched for ``STALE_AFTER_S``."""
    last = last_sign_of_life(recording)
    if recording.finished or last is None:
        return False
    limit = get_settings().worker_lost_after_s if recording.status in RUNNING else STALE_AFTER_S
    return (utcnow() - last).total_seconds() > limit


STAGE_LABELS = {
    "queued": "Queued",
    "calibrating": "Calibrating",
    "pose": "Pose",
    "scoring": "Scoring",
    "done": "Done",
    "failed": "Failed",
    # states of the delivery, not of the pipeline (app/services/jobs.py)
    "unsent": "Queued: the analysis starts when the job queue is back",
    "lost": "Worker lost, will resume",
    "requeued": "Queued again after a lost worker",
}


def status_payload(recording: Recording) -> dict[str, object]:
    stale = is_stale(recording)
    unsent = waiting_for_queue(recording)
    label = STAGE_LABELS.get(recording.status, recording.status)
    if recording.status == Status.pose.value and recording.stage:
        label = recording.stage.capitalize()
    if stale and recording.status in RUNNING:
        label = STAGE_LABELS["lost"]
    elif unsent:
        label = STAGE_LABELS["unsent"]
    elif recording.status == Status.queued.value and recording.stage == "requeued":
        label = STAGE_LABELS["requeued"]
    return {
        "id": recording.id,
        "status": recording.status,
        "stage": recording.stage,
        "progress": round(recording.progress, 4),
        "label": label,
        "finished": recording.finished,
        "stale": stale,
        "waiting_for_queue": unsent,
        "error_code": recording.error_code,
        "error_reason": recording.error_reason,
    }
