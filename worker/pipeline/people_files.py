"""people.json and the people frame in an analysis folder (issue 10).

people.json:
    frame            "people_frame.jpg": the representative sampled frame, faces blurred,
                     at the recording's own size (boxes are in its pixels)
    frame_time_s     its time in the clip, s
    sample_times_s   the sampled frames the people were found on, s
    people           [{index, box [x0, y0, x1, y1], head [x0, y0, x1, y1], shoulders [x, y] |
                     null, frontal 0-1, face_score 0-1, seen_fraction 0-1, score, patient bool}]
                     in recording px on that frame
    patient          index of the patient (null when nobody was found)
    rule             behind_box | frontal_central_largest | only_person | chosen_by_user | none
    margin           0-1, how clear the choice was (1 = nobody else, or the user's choice)
    clear            margin >= CLEAR_MARGIN (an unclear choice is flagged to the therapist)
    decided_by       the cue that gave the lead: frontal | central | size | box | user | ""
    wins             fraction of the sampled frames on which the patient led the runner-up

summary.json["people"] = {count, patient, rule, margin, clear, decided_by, wins}.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from worker.pipeline.people import PeopleResult

log = logging.getLogger(__name__)

PEOPLE_JSON = "people.json"
PEOPLE_FRAME = "people_frame.jpg"
CLEAR_MARGIN = 0.25  # written as "clear"; app/services/people.py reads it (older files: margin)


def as_json(result: PeopleResult) -> dict[str, Any]:
    """people.json: the people on the representative frame and the choice."""
    people = []
    for i in range(len(result.tracks)):
        p = result.on_frame(i)
        if p is None:
            continue
        people.append({
            "index": i,
            "box": [round(v, 1) for v in p.box],
            "head": [round(v, 1) for v in p.head],
            "shoulders": [round(float(v), 1) for v in p.shoulders] if np.isfinite(
                p.shoulders).all() else None,
            "frontal": round(p.frontal, 3),
            "face_score": round(p.face_score, 3),
            "seen_fraction": round(len(result.tracks[i].seen()) / len(result.tracks[i].at), 3),
            "score": result.scores[i] if i < len(result.scores) else None,
            "patient": i == result.patient,
        })  # fmt: skip
    return {
        "frame": PEOPLE_FRAME,
        "frame_time_s": float(result.sample_times_s[result.frame_index])
        if len(result.sample_times_s)
        else None,
        "sample_times_s": [round(float(t), 3) for t in result.sample_times_s],
        "people": people,
        "patient": result.patient,
        "rule": result.rule,
        "margin": result.margin,
        "clear": result.margin >= CLEAR_MARGIN,
        "decided_by": result.decided_by,
        "wins": result.wins,
    }


def summary_block(result: PeopleResult) -> dict[str, Any]:
    """summary.json["people"]: count, patient index, rule, clarity."""
    return {
        "count": len(result.tracks),
        "patient": result.patient,
        "rule": result.rule,
        "margin": result.margin,
        "clear": result.margin >= CLEAR_MARGIN,
        "decided_by": result.decided_by,
        "wins": result.wins,
    }


def write_people(result: PeopleResult, folder: str | Path, faces_params: Any = None) -> None:
    """Write people.json and people_frame.jpg (faces and every person's head blurred, when
    ``worker.pipeline.faces`` is installed) into ``folder``, and summary.json's "people"."""
    from worker.pipeline import artifacts

    folder = Path(folder)
    data = as_json(result)
    (folder / PEOPLE_JSON).write_text(json.dumps(artifacts.finite_json(data), indent=2))
    blurred = _write_frame(result, folder, faces_params)
    summary_path = folder / artifacts.SUMMARY_JSON
    if summary_path.is_file():
        summary = artifacts.read_summary(folder)
        summary.pop("schema", None)
        summary["people"] = summary_block(result)
        if blurred is not None and "faces" in summary:
            summary["faces"].setdefault("regions", {})[PEOPLE_FRAME] = blurred
        artifacts.write_summary(summary_path, summary)


def _write_frame(result: PeopleResult, folder: Path, faces_params: Any) -> int | None:
    """The representative frame at the recording's size; returns the regions blurred (None
    when blurring is not available: the frame is then not written at all)."""
    import cv2

    if result.frame is None:
        return None
    s = result.frame_scale
    rgb = result.frame
    if s != 1.0:
        size = (round(rgb.shape[1] / s), round(rgb.shape[0] / s))
        rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_LINEAR)
    heads = [p.head for i in range(len(result.tracks)) if (p := result.on_frame(i))]
    try:
        from worker.pipeline import faces
    except ImportError:  # never write an unblurred face
        log.warning("people frame not written: face blurring unavailable")
        return None
    out, regions = faces.blur_faces(np.ascontiguousarray(rgb), heads, faces_params)
    faces.write_blurred(folder / PEOPLE_FRAME, out)
    return len(regions)
