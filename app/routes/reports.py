"""The patient report across visits, the two-visit comparison, and their exports."""

from __future__ import annotations

import datetime as dt
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import FileResponse, Response

from app import exports
from app.deps import CurrentUser, PatientDep, RecordingDep, SessionDep
from app.services import artifact_cache as cache
from app.services import audit, report
from app.templating import STATIC_DIR, render

router = APIRouter()
VisitId = Annotated[int | None, Query(ge=1, le=2**31 - 1)]


@router.get("/patients/{patient_id}/report")
def patient_report(
    request: Request, session: SessionDep, user: CurrentUser, patient: PatientDep,
    a: VisitId = None, b: VisitId = None,
) -> Response:  # fmt: skip
    audit.record(session, user=user, action="view", object_type="report", object_id=patient.id)
    session.commit()
    ctx = report.patient_report(session, patient=patient, a=a, b=b)
    return render(request, "report.html", {"patient": patient, "today": dt.date.today(), **ctx})


@router.get("/patients/{patient_id}/compare")
def patient_compare(
    request: Request, session: SessionDep, user: CurrentUser, patient: PatientDep,
    a: VisitId = None, b: VisitId = None,
) -> Response:  # fmt: skip
    audit.record(session, user=user, action="view", object_type="report", object_id=patient.id,
                 detail="compare")  # fmt: skip
    session.commit()
    ctx = report.compare_context(session, patient=patient, a=a, b=b)
    return render(request, "compare.html", {"patient": patient, **ctx})


@router.get("/patients/{patient_id}/report.csv")
def patient_report_csv(session: SessionDep, user: CurrentUser, patient: PatientDep) -> Response:
    audit.record(session, user=user, action="download", object_type="report",
                 object_id=patient.id, detail="report.csv")  # fmt: skip
    session.commit()
    ctx = report.patient_report(session, patient=patient, figures=False)
    text = exports.report_csv(report.report_rows_for_csv(ctx["rows"]))
    name = f"report-{patient.code}.csv".replace('"', "")
    headers = {"Content-Disposition": f'attachment; filename="{name}"'}
    return Response(text, media_type="text/csv; charset=utf-8", headers=headers)


@router.get("/recordings/{recording_id}/angles.mot")
def recording_mot(session: SessionDep, user: CurrentUser, rec: RecordingDep) -> Response:
    """The recording's angle time series as an OpenSim motion file (OpenCap, Sports2D)."""
    table = cache.angle_table(cache.stored(rec.artifact_dir))
    if table is None:
        raise HTTPException(404, "Not analysed yet.")
    audit.record(session, user=user, action="download", object_type="recording",
                 object_id=rec.id, detail="angles.mot")  # fmt: skip
    session.commit()
    text = exports.mot(table.times_s, table.values, table.valid, name=f"recording-{rec.id}")
    headers = {"Content-Disposition": f'attachment; filename="recording-{rec.id}-angles.mot"'}
    return Response(text, media_type="text/plain; charset=utf-8", headers=headers)


@router.get("/favicon.ico", include_in_schema=False)
def favicon() -> Response:
    """Browsers ask for /favicon.ico on every page whatever the page links to."""
    return FileResponse(STATIC_DIR / "favicon.svg", media_type="image/svg+xml")
