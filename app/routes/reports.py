"""The patient report across visits."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response

from app.deps import CurrentUser, PatientDep, SessionDep
from app.services import audit, results
from app.templating import render

router = APIRouter()


@router.get("/patients/{patient_id}/report")
def patient_report(
    request: Request, session: SessionDep, user: CurrentUser, patient: PatientDep
) -> Response:
    audit.record(session, user=user, action="view", object_type="report", object_id=patient.id)
    session.commit()
    ctx = results.patient_report(session, patient=patient)
    return render(request, "report.html", {"patient": patient, **ctx})
