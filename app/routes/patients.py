"""Therapist pages: patients (list, search, create, edit) and their visits."""

from __future__ import annotations

import datetime as dt
from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.responses import RedirectResponse, Response

from app.deps import CsrfDep, CurrentUser, FormDep, PatientDep, SessionDep, VisitDep
from app.schemas import FormError, PatientForm, VisitForm
from app.services import audit, calibration, patients, results
from app.templating import flash, render

router = APIRouter(dependencies=[CsrfDep])
PAGE = 50


@router.get("/patients")
def patient_list(
    request: Request,
    session: SessionDep,
    user: CurrentUser,
    q: Annotated[str, Query(max_length=200)] = "",
    page: Annotated[int, Query(ge=1, le=1_000_000)] = 1,
) -> Response:
    rows, total = patients.search_patients(session, q=q, limit=PAGE, offset=(page - 1) * PAGE)
    pages = max(1, -(-total // PAGE))
    trends = patients.latest_scores(session, patient_ids=[r.patient.id for r in rows])
    band = results.healthy_range(results.active_reference(session))
    ctx = {"rows": rows, "q": q, "page": page, "pages": pages, "total": total,
           "trends": trends, "mdc": band.mdc if band else None}  # fmt: skip
    return render(request, "patients.html", ctx)


@router.get("/patients/new")
def patient_new(request: Request, user: CurrentUser) -> Response:
    return render(request, "patient_form.html", {"patient": None, "form": {}, "error": None})


@router.post("/patients")
def patient_create(
    request: Request, session: SessionDep, user: CurrentUser, form: FormDep
) -> Response:
    try:
        p = patients.save_patient(session, patient=None, data=PatientForm.parse(form))
    except FormError as exc:
        session.rollback()
        ctx = {"patient": None, "form": form, "error": str(exc)}
        return render(request, "patient_form.html", ctx, status_code=422)
    audit.record(session, user=user, action="create", object_type="patient", object_id=p.id)
    session.commit()
    flash(request, "Patient created.")
    return RedirectResponse(f"/patients/{p.id}", status_code=303)


@router.get("/patients/{patient_id}")
def patient_page(
    request: Request, session: SessionDep, user: CurrentUser, patient: PatientDep
) -> Response:
    audit.record(session, user=user, action="view", object_type="patient", object_id=patient.id)
    session.commit()
    ctx = {"patient": patient, "today": dt.date.today().isoformat()}
    return render(request, "patient.html", ctx)


@router.get("/patients/{patient_id}/edit")
def patient_edit(
    request: Request, session: SessionDep, user: CurrentUser, patient: PatientDep
) -> Response:
    audit.record(session, user=user, action="view_edit", object_type="patient",
                 object_id=patient.id)  # fmt: skip
    session.commit()
    return render(request, "patient_form.html", {"patient": patient, "form": {}, "error": None})


@router.post("/patients/{patient_id}")
def patient_update(
    request: Request, session: SessionDep, user: CurrentUser, patient: PatientDep, form: FormDep
) -> Response:
    before = audit.snapshot(patient)
    try:
        patients.save_patient(session, patient=patient, data=PatientForm.parse(form))
    except FormError as exc:
        session.rollback()
        ctx = {"patient": patient, "form": form, "error": str(exc)}
        return render(request, "patient_form.html", ctx, status_code=422)
    audit.record(session, user=user, action="update", object_type="patient", object_id=patient.id,
                 changes=audit.diff(before, audit.snapshot(patient)))  # fmt: skip
    session.commit()
    flash(request, "Patient saved.")
    return RedirectResponse(f"/patients/{patient.id}", status_code=303)


@router.post("/patients/{patient_id}/visits")
def visit_create(
    request: Request, session: SessionDep, user: CurrentUser, patient: PatientDep, form: FormDep
) -> Response:
    try:
        v = patients.save_visit(session, patient=patient, visit=None, data=VisitForm.parse(form))
    except FormError as exc:
        session.rollback()
        flash(request, str(exc), "error")  # the form lives on the patient page
        return RedirectResponse(f"/patients/{patient.id}", status_code=303)
    audit.record(session, user=user, action="create", object_type="visit", object_id=v.id)
    session.commit()
    return RedirectResponse(f"/visits/{v.id}", status_code=303)


@router.get("/visits/{visit_id}")
def visit_page(
    request: Request, session: SessionDep, user: CurrentUser, visit: VisitDep
) -> Response:
    audit.record(session, user=user, action="view", object_type="visit", object_id=visit.id)
    session.commit()
    setups = calibration.list_camera_setups(session)
    ctx = {"visit": visit, "patient": visit.patient, "camera_setups": setups}
    return render(request, "visit.html", ctx)


@router.post("/visits/{visit_id}")
def visit_update(
    request: Request, session: SessionDep, user: CurrentUser, visit: VisitDep, form: FormDep
) -> Response:
    before = audit.snapshot(visit)
    try:
        data = VisitForm.parse(form)
        patients.save_visit(session, patient=visit.patient, visit=visit, data=data)
    except FormError as exc:
        session.rollback()
        flash(request, str(exc), "error")
        return RedirectResponse(f"/visits/{visit.id}", status_code=303)
    audit.record(session, user=user, action="update", object_type="visit", object_id=visit.id,
                 changes=audit.diff(before, audit.snapshot(visit)))  # fmt: skip
    session.commit()
    flash(request, "Visit saved.")
    return RedirectResponse(f"/visits/{visit.id}", status_code=303)
