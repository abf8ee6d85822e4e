"""Admin pages: users, healthy subjects and their recordings, reference versions, audit log."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import RedirectResponse, Response

from app.deps import (
    AdminUser,
    CsrfDep,
    FormDep,
    HealthySubjectDep,
    ManagedUser,
    ReferenceSetDep,
    SessionDep,
    SettingsDep,
)
from app.routes.recordings import receive_upload
from app.schemas import (
    FormError,
    HealthySubjectForm,
    ReferenceBuildForm,
    UserActiveForm,
    UserForm,
)
from app.services import audit, calibration, jobs, references, results, users
from app.services.users import UserError
from app.templating import flash, render

router = APIRouter(prefix="/admin", dependencies=[CsrfDep])
AUDIT_PAGE = 200


def _back(path: str) -> RedirectResponse:
    return RedirectResponse(path, status_code=303)


@router.get("/users")
def user_list(request: Request, session: SessionDep, admin: AdminUser) -> Response:
    return render(request, "admin_users.html", {"users": users.list_users(session), "new": None})


@router.post("/users")
def user_create(request: Request, session: SessionDep, admin: AdminUser, form: FormDep) -> Response:
    data = UserForm.parse(form)
    password = data.password or users.new_password()
    try:
        u = users.create_user(session, email=data.email, password=password, role=data.role)
    except UserError as exc:
        session.rollback()
        flash(request, str(exc), "error")
        return _back("/admin/users")
    audit.record(session, user=admin, action="create", object_type="user", object_id=u.id)
    session.commit()
    # a generated password is shown once, on this response; a chosen one never
    new = {"email": u.email, "password": None if data.password else password}
    return render(request, "admin_users.html", {"users": users.list_users(session), "new": new})


@router.post("/users/{user_id}/active")
def user_set_active(
    request: Request, session: SessionDep, admin: AdminUser, target: ManagedUser, form: FormDep
) -> Response:
    active = UserActiveForm.parse(form).active
    try:
        users.set_active(session, user=target, active=active, by=admin)
    except UserError as exc:
        flash(request, str(exc), "error")
        return _back("/admin/users")
    action = "enable" if active else "disable"
    audit.record(session, user=admin, action=action, object_type="user", object_id=target.id)
    session.commit()
    return _back("/admin/users")


@router.get("/audit")
def audit_log(request: Request, session: SessionDep, admin: AdminUser, page: int = 1) -> Response:
    page = max(page, 1)
    events = audit.recent(session, limit=AUDIT_PAGE, offset=(page - 1) * AUDIT_PAGE)
    return render(request, "admin_audit.html", {"events": events, "page": page})


@router.get("/healthy")
def healthy_list(request: Request, session: SessionDep, admin: AdminUser) -> Response:
    return render(request, "admin_healthy.html", {"subjects": references.list_subjects(session)})


@router.post("/healthy")
def healthy_create(
    request: Request, session: SessionDep, admin: AdminUser, form: FormDep
) -> Response:
    try:
        subj = references.create_subject(session, data=HealthySubjectForm.parse(form))
    except FormError as exc:
        session.rollback()
        flash(request, str(exc), "error")
        return _back("/admin/healthy")
    audit.record(
        session, user=admin, action="create", object_type="healthy_subject", object_id=subj.id
    )
    session.commit()
    return _back(f"/admin/healthy/{subj.id}")


@router.get("/healthy/{subject_id}")
def healthy_page(request: Request, session: SessionDep, subject: HealthySubjectDep) -> Response:
    setups = calibration.list_camera_setups(session)
    return render(request, "admin_subject.html", {"subject": subject, "camera_setups": setups})


@router.post("/healthy/{subject_id}/recordings")
async def healthy_upload(
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    admin: AdminUser,
    subject: HealthySubjectDep,
) -> Response:
    return await receive_upload(request, session, settings, admin, healthy=subject)


@router.get("/references")
def reference_list(request: Request, session: SessionDep, admin: AdminUser) -> Response:
    ctx = {
        "references": references.list_references(session),
        "recordings": references.analysed_healthy_recordings(session),
    }
    return render(request, "admin_references.html", ctx)


@router.post("/references")
def reference_build(
    request: Request, session: SessionDep, admin: AdminUser, form: FormDep
) -> Response:
    ids = ReferenceBuildForm.parse(form).recording_id
    try:
        ref = references.create_reference_set(session, recording_ids=ids, user=admin)
    except FormError as exc:
        session.rollback()
        flash(request, str(exc), "error")
        return _back("/admin/references")
    audit.record(session, user=admin, action="build", object_type="reference", object_id=ref.id)
    session.commit()  # the row exists before the job does
    jobs.enqueue_reference_build(reference_set_id=ref.id)
    return _back(f"/admin/references/{ref.id}")


@router.get("/references/{reference_id}")
def reference_page(request: Request, session: SessionDep, ref: ReferenceSetDep) -> Response:
    ctx = results.reference_context(session, reference=ref)
    return render(request, "admin_reference.html", ctx)


@router.post("/references/{reference_id}/activate")
def reference_activate(
    request: Request, session: SessionDep, admin: AdminUser, ref: ReferenceSetDep
) -> Response:
    try:
        references.activate(session, reference=ref)
    except FormError as exc:
        flash(request, str(exc), "error")
        return _back(f"/admin/references/{ref.id}")
    audit.record(session, user=admin, action="activate", object_type="reference", object_id=ref.id)
    session.commit()
    flash(request, f"Reference {ref.version} is now active.")
    return _back(f"/admin/references/{ref.id}")


@router.post("/references/{reference_id}/rescore")
def reference_rescore(
    request: Request, session: SessionDep, admin: AdminUser, ref: ReferenceSetDep
) -> Response:
    if not ref.artifact_path:
        flash(request, "This reference has not been built yet.", "error")
        return _back(f"/admin/references/{ref.id}")
    audit.record(session, user=admin, action="rescore", object_type="reference", object_id=ref.id)
    session.commit()
    jobs.enqueue_rescore(reference_set_id=ref.id)
    flash(request, f"Re-scoring all analysed recordings against {ref.version} in the background.")
    return _back(f"/admin/references/{ref.id}")
