"""Admin pages: users, healthy subjects and their recordings, reference versions, audit log."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import RedirectResponse, Response

from app.deps import AdminUser, CsrfDep, SessionDep, SettingsDep
from app.models import HealthySubject, ReferenceSet, User
from app.routes.patients import _form
from app.routes.recordings import receive_upload
from app.services import audit, calibration, jobs, references, results, users
from app.services.patients import FormError
from app.services.users import UserError
from app.templating import flash, render

router = APIRouter(prefix="/admin", dependencies=[CsrfDep])


@router.get("/users")
def user_list(request: Request, session: SessionDep, admin: AdminUser) -> Response:
    return render(request, "admin_users.html", {"users": users.list_users(session), "new": None})


@router.post("/users")
async def user_create(request: Request, session: SessionDep, admin: AdminUser) -> Response:
    form = await _form(request)
    try:
        password = form.get("password") or users.new_password()
        u = users.create_user(
            session,
            email=form.get("email", ""),
            password=password,
            role=form.get("role", "therapist"),
        )
    except UserError as exc:
        session.rollback()
        flash(request, str(exc), "error")
        return RedirectResponse("/admin/users", status_code=303)
    audit.record(session, user=admin, action="create", object_type="user", object_id=u.id)
    session.commit()
    shown = None if form.get("password") else password
    return render(
        request,
        "admin_users.html",
        {"users": users.list_users(session), "new": {"email": u.email, "password": shown}},
    )


@router.post("/users/{user_id}/active")
async def user_set_active(
    request: Request, session: SessionDep, admin: AdminUser, user_id: int
) -> Response:
    u = session.get(User, user_id)
    if u is None:
        raise HTTPException(404, "No such user.")
    form = await _form(request)
    active = form.get("active") == "1"
    try:
        users.set_active(session, user=u, active=active, by=admin)
    except UserError as exc:
        flash(request, str(exc), "error")
        return RedirectResponse("/admin/users", status_code=303)
    audit.record(
        session,
        user=admin,
        action="enable" if active else "disable",
        object_type="user",
        object_id=u.id,
    )
    session.commit()
    return RedirectResponse("/admin/users", status_code=303)


@router.get("/audit")
def audit_log(request: Request, session: SessionDep, admin: AdminUser, page: int = 1) -> Response:
    page = max(page, 1)
    events = audit.recent(session, limit=200, offset=(page - 1) * 200)
    return render(request, "admin_audit.html", {"events": events, "page": page})


@router.get("/healthy")
def healthy_list(request: Request, session: SessionDep, admin: AdminUser) -> Response:
    return render(request, "admin_healthy.html", {"subjects": references.list_subjects(session)})


@router.post("/healthy")
async def healthy_create(request: Request, session: SessionDep, admin: AdminUser) -> Response:
    form = await _form(request)
    try:
        subj = references.apply_subject_form(session, form=form)
    except FormError as exc:
        session.rollback()
        flash(request, str(exc), "error")
        return RedirectResponse("/admin/healthy", status_code=303)
    audit.record(
        session, user=admin, action="create", object_type="healthy_subject", object_id=subj.id
    )
    session.commit()
    return RedirectResponse(f"/admin/healthy/{subj.id}", status_code=303)


def _subject(session: SessionDep, subject_id: int) -> HealthySubject:
    subj = session.get(HealthySubject, subject_id)
    if subj is None:
        raise HTTPException(404, "No such healthy subject.")
    return subj


@router.get("/healthy/{subject_id}")
def healthy_page(
    request: Request, session: SessionDep, admin: AdminUser, subject_id: int
) -> Response:
    setups = calibration.list_camera_setups(session)
    ctx = {"subject": _subject(session, subject_id), "camera_setups": setups}
    return render(request, "admin_subject.html", ctx)


@router.post("/healthy/{subject_id}/recordings")
async def healthy_upload(
    request: Request, session: SessionDep, settings: SettingsDep, admin: AdminUser, subject_id: int
) -> Response:
    subj = _subject(session, subject_id)
    return await receive_upload(request, session, settings, admin, healthy=subj)


@router.get("/references")
def reference_list(request: Request, session: SessionDep, admin: AdminUser) -> Response:
    return render(
        request,
        "admin_references.html",
        {
            "references": references.list_references(session),
            "recordings": references.analysed_healthy_recordings(session),
        },
    )


@router.post("/references")
async def reference_build(request: Request, session: SessionDep, admin: AdminUser) -> Response:
    form = await request.form()
    ids = [int(v) for v in form.getlist("recording_id") if isinstance(v, str) and v.isdigit()]
    try:
        ref = references.create_reference_set(session, recording_ids=ids, user=admin)
    except FormError as exc:
        session.rollback()
        flash(request, str(exc), "error")
        return RedirectResponse("/admin/references", status_code=303)
    audit.record(session, user=admin, action="build", object_type="reference", object_id=ref.id)
    session.commit()
    jobs.enqueue_reference_build(reference_set_id=ref.id)
    return RedirectResponse(f"/admin/references/{ref.id}", status_code=303)


def _reference(session: SessionDep, reference_id: int) -> ReferenceSet:
    ref = session.get(ReferenceSet, reference_id)
    if ref is None:
        raise HTTPException(404, "No such reference version.")
    return ref


@router.get("/references/{reference_id}")
def reference_page(
    request: Request, session: SessionDep, admin: AdminUser, reference_id: int
) -> Response:
    ref = _reference(session, reference_id)
    ctx: dict[str, Any] = {"ref": ref, "members": ref.members}
    ctx.update(results.reference_figures(ref))
    return render(request, "admin_reference.html", ctx)


@router.post("/references/{reference_id}/activate")
def reference_activate(
    request: Request, session: SessionDep, admin: AdminUser, reference_id: int
) -> Response:
    ref = _reference(session, reference_id)
    try:
        references.activate(session, reference=ref)
    except FormError as exc:
        flash(request, str(exc), "error")
        return RedirectResponse(f"/admin/references/{ref.id}", status_code=303)
    audit.record(session, user=admin, action="activate", object_type="reference", object_id=ref.id)
    session.commit()
    flash(request, f"Reference {ref.version} is now active.")
    return RedirectResponse(f"/admin/references/{ref.id}", status_code=303)


@router.post("/references/{reference_id}/rescore")
def reference_rescore(
    request: Request, session: SessionDep, admin: AdminUser, reference_id: int
) -> Response:
    ref = _reference(session, reference_id)
    if not ref.artifact_path:
        flash(request, "This reference has not been built yet.", "error")
        return RedirectResponse(f"/admin/references/{ref.id}", status_code=303)
    audit.record(session, user=admin, action="rescore", object_type="reference", object_id=ref.id)
    session.commit()
    jobs.enqueue_rescore(reference_set_id=ref.id)
    flash(request, f"Re-scoring all analysed recordings against {ref.version} in the background.")
    return RedirectResponse(f"/admin/references/{ref.id}", status_code=303)
