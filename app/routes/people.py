"""The people found in a recording: their frame, and the therapist choosing the patient."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse, RedirectResponse, Response

from app.deps import CsrfDep, CurrentUser, FormDep, RecordingDep, SessionDep, SettingsDep
from app.models import Status
from app.services import audit, face_privacy, jobs, people

router = APIRouter(dependencies=[CsrfDep])


@router.get("/recordings/{recording_id}/people/frame.jpg")
def people_frame(settings: SettingsDep, rec: RecordingDep) -> Response:
    path = people.frame_path(rec)
    if path is None:
        raise HTTPException(404, "This recording has no people frame.")
    return FileResponse(face_privacy.served_image(path, path.parent, settings))


@router.post("/recordings/{recording_id}/person")
def choose_person(
    session: SessionDep, user: CurrentUser, rec: RecordingDep, form: FormDep
) -> Response:
    """One button per person (works without JavaScript): analyse again for that person."""
    if rec.status != Status.done.value:
        raise HTTPException(409, "Wait until the current analysis has finished.")
    raw = form.get("person")
    try:
        person = int(raw) if isinstance(raw, str) else -1
        people.choose(session, recording=rec, person=person)
    except (ValueError, people.PersonChoiceError):
        raise HTTPException(400, "Choose one of the people found.") from None
    audit.record(session, user=user, action="choose_person", object_type="recording",
                 object_id=rec.id, detail=str(person))  # fmt: skip
    session.commit()
    jobs.enqueue_analysis(session, recording=rec)
    session.commit()
    return RedirectResponse(f"/recordings/{rec.id}", status_code=303)
