"""The people found in a recording and the patient chosen, for the recording page (issue 10).

Reads the analysis folder's people.json (``worker.pipeline.people_files``); a therapist's
choice is stored on the recording (``Recording.person_choice``) and the analysis job, which
reads it, runs again for that person. The caller commits and enqueues.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session

from app.models import Recording, Status
from app.services import artifact_cache as cache
from app.services.recordings import reset_for_retry
from worker.pipeline.people_files import PEOPLE_FRAME, PEOPLE_JSON

log = logging.getLogger(__name__)

RULE_WORDS = {
    "behind_box": "seated behind the box",
    "frontal_central_largest": "the most frontal, central and largest person",
    "only_person": "the only person in view",
    "chosen_by_user": "chosen by the therapist",
    "none": "nobody found",
}
# the cue that put the patient ahead (people.json "decided_by")
CUE_WORDS = {
    "frontal": "facing the camera most",
    "central": "nearest the middle of the picture",
    "size": "largest in the picture",
    "box": "seated behind the box",
}


class PersonChoiceError(ValueError):
    """The chosen person is not one of the people found."""


def read_people(folder: Path | None) -> dict[str, Any] | None:
    """people.json of an analysis folder, or None when there is none (older analyses)."""
    if folder is None or not (folder / PEOPLE_JSON).is_file():
        return None
    try:
        data: dict[str, Any] = json.loads((folder / PEOPLE_JSON).read_text())
    except (OSError, ValueError):
        log.warning("people.json unreadable in %s", folder.name)
        return None
    return data


def people_view(recording: Recording, summary: dict[str, Any] | None) -> dict[str, Any] | None:
    """What _people.html shows: the frame, each person's outline in percent of the frame (so
    it scales with the picture), who the patient is and why; None when there is nothing."""
    folder = cache.stored(recording.artifact_dir)
    data = read_people(folder)
    if data is None or summary is None:
        return None
    media = summary.get("media") or {}
    w, h = float(media.get("width") or 0), float(media.get("height") or 0)
    if w <= 0 or h <= 0:
        return None
    people = []
    for p in data.get("people", []):
        x0, y0, x1, y1 = p["box"]
        hx0, hy0, hx1, hy1 = p["head"]
        people.append({
            "index": p["index"],
            "number": p["index"] + 1,
            "patient": bool(p["patient"]),
            "box": [100 * x0 / w, 100 * y0 / h, 100 * (x1 - x0) / w, 100 * (y1 - y0) / h],
            "head": [100 * hx0 / w, 100 * hy0 / h, 100 * (hx1 - hx0) / w, 100 * (hy1 - hy0) / h],
        })  # fmt: skip
    rule = str(data.get("rule", "none"))
    frame = folder is not None and (folder / PEOPLE_FRAME).is_file()
    return {
        "frame_url": f"/recordings/{recording.id}/people/frame.jpg" if frame else None,
        "people": people,
        "patient": data.get("patient"),
        "rule": rule,
        "rule_words": RULE_WORDS.get(rule, rule),
        "margin": data.get("margin"),
        # people.json says whether the choice was clear; older files only have the margin
        "clear": bool(data["clear"]) if "clear" in data else (data.get("margin") or 0) >= 0.25,
        "decided_by": CUE_WORDS.get(str(data.get("decided_by") or "")),
        "wins": data.get("wins"),
        "choice": recording.person_choice,
        "running": recording.status not in (Status.done.value, Status.failed.value),
    }


def frame_path(recording: Recording) -> Path | None:
    """The people frame (faces blurred when written) of a recording's analysis, if any."""
    folder = cache.stored(recording.artifact_dir)
    path = folder / PEOPLE_FRAME if folder is not None else None
    return path if path is not None and path.is_file() else None


def choose(session: Session, *, recording: Recording, person: int) -> None:
    """Store the therapist's choice and set the recording to be analysed again for that person
    (the caller commits, then enqueues the analysis). The analysis folder is replaced only when
    the new analysis is complete.

    Raises:
        PersonChoiceError: ``person`` is not an index in the recording's people.json.
    """
    data = read_people(cache.stored(recording.artifact_dir)) or {}
    known = {int(p["index"]) for p in data.get("people", [])}
    if person not in known:
        raise PersonChoiceError(f"There is no person {person + 1} in this recording.")
    recording.person_choice = person
    reset_for_retry(session, recording=recording)
