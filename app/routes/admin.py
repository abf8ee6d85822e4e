"""Admin pages: users, healthy subjects and their recordings, reference versions, audit log."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.responses import RedirectResponse, Response

from app.deps import (
    MAX_ID,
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
    UserRoleForm,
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


def _users_page(
    request: Request, session: SessionDep, new: dict[str, str | None] | None
) -> Response:
    return render(request, "admin_users.html", {"users": users.list_users(session), "new": new})


@router.post("/users")
def user_create(request: Request, session: SessionDep, admin: AdminUser, form: FormDep) -> Response:
    """The password (chosen, or generated and shown once) is one-time: the new user changes it
    at first login."""
    data = UserForm.parse(form)
    try:
        password = data.password or users.one_time_password(data.email)
        u = users.create_user(
            session, email=data.email, password=password, role=data.role, one_time=True
        )
    except UserError as exc:
        session.rollback()
        flash(request, str(exc), "error")
        return _back("/admin/users")
    audit.record(session, user=admin, action="create", object_type="user", object_id=u.id,
                 changes={"after": audit.snapshot(u)})  # fmt: skip
    session.commit()
    # a generated password is shown once, on this response; a chosen one never
    new = {"email": u.email, "password": None if data.password else password}
    return _users_page(request, session, new)


@router.post("/users/{user_id}/active")
def user_set_active(
    request: Request, session: SessionDep, admin: AdminUser, target: ManagedUser, form: FormDep
) -> Response:
    """Disabling ends the user's logins; the last active admin cannot be disabled."""
    active = UserActiveForm.parse(form).active
    before = audit.snapshot(target)
    try:
        users.set_active(session, user=target, active=active, by=admin)
    except UserError as exc:
        session.rollback()
        flash(request, str(exc), "error")
        return _back("/admin/users")
    action = "enable" if active else "disable"
    audit.record(session, user=admin, action=action, object_type="user", object_id=target.id,
                 changes=audit.diff(before, audit.snapshot(target)))  # fmt: skip
    session.commit()
    return _back("/admin/users")


@router.post("/users/{user_id}/role")
def user_set_role(
    request: Request, session: SessionDep, admin: AdminUser, target: ManagedUser, form: FormDep
) -> Response:
    """The last active admin cannot be demoted (oneself included)."""
    before = audit.snapshot(target)
    try:
        users.set_role(session, user=target, role=UserRoleForm.parse(form).role)
    except (FormError, UserError) as exc:
        session.rollback()
        flash(request, str(exc), "error")
        return _back("/admin/users")
    audit.record(session, user=admin, action="role", object_type="user", object_id=target.id,
                 changes=audit.diff(before, audit.snapshot(target)))  # fmt: skip
    session.commit()
    flash(request, f"{target.email} is now {target.role}.")
    return _back("/admin/users")


@router.post("/users/{user_id}/password")
def user_reset_password(
    request: Request, session: SessionDep, admin: AdminUser, target: ManagedUser
) -> Response:
    """A one-time password, shown once on this page; the user's logins end."""
    password = users.reset_password(session, user=target)
    audit.record(session, user=admin, action="password_reset", object_type="user",
                 object_id=target.id)  # fmt: skip
    session.commit()
    return _users_page(request, session, {"email": target.email, "password": password})


@router.get("/audit")
def audit_log(
    request: Request,
    session: SessionDep,
    admin: AdminUser,
    page: Annotated[int, Query(ge=1, le=1_000_000)] = 1,
    action: Annotated[str, Query(max_length=32)] = "",
    user: Annotated[str, Query(max_length=254)] = "",
    object_type: Annotated[str, Query(max_length=32)] = "",
    object_id: Annotated[str, Query(max_length=12)] = "",  # blank in the search form: any
    address: Annotated[str, Query(max_length=64)] = "",
) -> Response:
    oid = object_id.strip()
    ident = int(oid) if oid.isascii() and oid.isdigit() and 0 < int(oid) <= MAX_ID else None
    search = audit.Search(action=action.strip(), user=user.strip(),
                          object_type=object_type.strip(), object_id=ident,
                          address=address.strip())  # fmt: skip
    events = audit.recent(session, limit=AUDIT_PAGE, offset=(page - 1) * AUDIT_PAGE, search=search)
    ctx = {
        "events": events,
        "page": page,
        "search": search,
        "actions": audit.known_actions(session),
        "object_types": audit.known_object_types(session),
        "page_size": AUDIT_PAGE,
    }
    return render(request, "admin_audit.html", ctx)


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
