"""Therapist pages: patients (list, search, create, edit) and their visits."""

from __future__ import annotations

import datetime as dt

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import RedirectResponse, Response

from app.deps import CsrfDep, CurrentUser, SessionDep
from app.models import Patient, Visit
from app.services import audit, calibration, patients
from app.services.patients import FormError
from app.templating import flash, render

router = APIRouter(dependencies=[CsrfDep])
PAGE = 50


def get_patient(session: SessionDep, patient_id: int) -> Patient:
    p = session.get(Patient, patient_id)
    if p is None:
        raise HTTPException(404, "No such patient.")
    return p


def get_visit(session: SessionDep, visit_id: int) -> Visit:
    v = session.get(Visit, visit_id)
    if v is None:
        raise HTTPException(404, "No such visit.")
    return v


async def _form(request: Request) -> dict[str, str]:
    form = await request.form()
    return {k: v for k, v in form.items() if isinstance(v, str)}


@router.get("/patients")
def patient_list(
    request: Request, session: SessionDep, user: CurrentUser, q: str = "", page: int = 1
) -> Response:
    page = max(page, 1)
    rows, total = patients.search_patients(session, q=q, limit=PAGE, offset=(page - 1) * PAGE)
    pages = max(1, -(-total // PAGE))
    return render(
        request,
        "patients.html",
        {"rows": rows, "q": q, "page": page, "pages": pages, "total": total},
    )


@router.get("/patients/new")
def patient_new(request: Request, user: CurrentUser) -> Response:
    return render(request, "patient_form.html", {"patient": None, "form": {}, "error": None})


@router.post("/patients")
async def patient_create(request: Request, session: SessionDep, user: CurrentUser) -> Response:
    form = await _form(request)
    try:
        p = patients.apply_patient_form(session, patient=None, form=form)
    except FormError as exc:
        session.rollback()
        return render(
            request,
            "patient_form.html",
            {"patient": None, "form": form, "error": str(exc)},
            status_code=422,
        )
    audit.record(session, user=user, action="create", object_type="patient", object_id=p.id)
    session.commit()
    flash(request, "Patient created.")
    return RedirectResponse(f"/patients/{p.id}", status_code=303)


@router.get("/patients/{patient_id}")
def patient_page(
    request: Request, session: SessionDep, user: CurrentUser, patient_id: int
) -> Response:
    p = get_patient(session, patient_id)
    audit.record(session, user=user, action="view", object_type="patient", object_id=p.id)
    session.commit()
    return render(request, "patient.html", {"patient": p, "today": dt.date.today().isoformat()})


@router.get("/patients/{patient_id}/edit")
def patient_edit(
    request: Request, session: SessionDep, user: CurrentUser, patient_id: int
) -> Response:
    p = get_patient(session, patient_id)
    return render(request, "patient_form.html", {"patient": p, "form": {}, "error": None})


@router.post("/patients/{patient_id}")
async def patient_update(
    request: Request, session: SessionDep, user: CurrentUser, patient_id: int
) -> Response:
    p = get_patient(session, patient_id)
    form = await _form(request)
    try:
        patients.apply_patient_form(session, patient=p, form=form)
    except FormError as exc:
        session.rollback()
        return render(
            request,
            "patient_form.html",
            {"patient": p, "form": form, "error": str(exc)},
            status_code=422,
        )
    audit.record(session, user=user, action="update", object_type="patient", object_id=p.id)
    session.commit()
    flash(request, "Patient saved.")
    return RedirectResponse(f"/patients/{p.id}", status_code=303)


@router.post("/patients/{patient_id}/visits")
async def visit_create(
    request: Request, session: SessionDep, user: CurrentUser, patient_id: int
) -> Response:
    p = get_patient(session, patient_id)
    form = await _form(request)
    try:
        v = patients.apply_visit_form(session, patient=p, visit=None, form=form)
    except FormError as exc:
        session.rollback()
        flash(request, str(exc), "error")
        return RedirectResponse(f"/patients/{p.id}", status_code=303)
    audit.record(session, user=user, action="create", object_type="visit", object_id=v.id)
    session.commit()
    return RedirectResponse(f"/visits/{v.id}", status_code=303)


@router.get("/visits/{visit_id}")
def visit_page(request: Request, session: SessionDep, user: CurrentUser, visit_id: int) -> Response:
    v = get_visit(session, visit_id)
    audit.record(session, user=user, action="view", object_type="visit", object_id=v.id)
    session.commit()
    setups = calibration.list_camera_setups(session)
    return render(
        request, "visit.html", {"visit": v, "patient": v.patient, "camera_setups": setups}
    )


@router.post("/visits/{visit_id}")
async def visit_update(
    request: Request, session: SessionDep, user: CurrentUser, visit_id: int
) -> Response:
    v = get_visit(session, visit_id)
    form = await _form(request)
    try:
        patients.apply_visit_form(session, patient=v.patient, visit=v, form=form)
    except FormError as exc:
        session.rollback()
        flash(request, str(exc), "error")
        return RedirectResponse(f"/visits/{v.id}", status_code=303)
    audit.record(session, user=user, action="update", object_type="visit", object_id=v.id)
    session.commit()
    flash(request, "Visit saved.")
    return RedirectResponse(f"/visits/{v.id}", status_code=303)
