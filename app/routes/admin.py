"""Admin pages: users, healthy subjects and their recordings, reference versions (build with
each candidate's quality, inspect, activate and re-score, import and export ``.bbtref``
files), audit log."""

from __future__ import annotations

import secrets
from functools import partial
from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse, RedirectResponse, Response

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
from app.models import ReferenceSet, RefStatus
from app.routes.recordings import receive_upload
from app.schemas import (
    FormError,
    HealthySubjectForm,
    ReferenceBuildForm,
    UserActiveForm,
    UserForm,
    UserRoleForm,
)
from app.services import (
    audit,
    calibration,
    jobs,
    reference_files,
    reference_quality,
    reference_view,
    references,
    users,
)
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
    return render(request, "admin_references.html", reference_view.build_page(session))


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
    doubtful = [c for c in reference_quality.candidates(session)
                if c.doubts and c.recording.id in set(ids)]  # fmt: skip
    detail = "; ".join(f"#{c.recording.id} {c.subject}: {', '.join(c.doubts)}" for c in doubtful)
    audit.record(session, user=admin, action="build", object_type="reference", object_id=ref.id,
                 detail=f"included although in doubt: {detail}" if detail else None)  # fmt: skip
    session.commit()  # the row exists before the job does
    if doubtful:
        flash(request, f"Included although in doubt (you ticked them): {detail}.", "error")
    try:
        jobs.enqueue_reference_build(reference_set_id=ref.id)
    except jobs.BROKER_ERRORS:
        # The row and its members stay (nothing is lost); it must not sit "building" forever.
        ref.status = RefStatus.failed.value
        ref.error_reason = ("The job queue was unreachable, so the build did not start. Tick "
                            "the recordings and build again once the queue is back.")  # fmt: skip
        session.commit()
        flash(request, ref.error_reason, "error")
    return _back(f"/admin/references/{ref.id}")


@router.post("/references/import")
async def reference_import(
    request: Request, session: SessionDep, settings: SettingsDep, admin: AdminUser
) -> Response:
    """A ``.bbtref`` file as the raw request body (the page's script sends it, with the CSRF
    header); ``?synthetic=1`` when the admin marked it synthetic. JSON answer."""
    qp = request.query_params
    name = qp.get("filename", "")[:200] or "reference.bbtref"
    settings.upload_tmp_dir.mkdir(parents=True, exist_ok=True)
    tmp = settings.upload_tmp_dir / f"import-{secrets.token_hex(8)}{reference_files.SUFFIX}"
    try:
        size = 0
        with tmp.open("wb") as fh:
            async for chunk in request.stream():
                size += len(chunk)
                if size > reference_files.MAX_BYTES:
                    return JSONResponse(
                        {"ok": False, "error": "The file is too large for a reference."}, 413
                    )
                fh.write(chunk)
        ref = await run_in_threadpool(
            partial(reference_files.import_file, session, path=tmp, user=admin, filename=name,
                    marked_synthetic=qp.get("synthetic") == "1")
        )  # fmt: skip
    except reference_files.ReferenceFileError as exc:
        session.rollback()
        return JSONResponse({"ok": False, "error": str(exc)}, 400)
    finally:
        tmp.unlink(missing_ok=True)
    detail = f"{name} ({ref.content_hash or ''}){' SYNTHETIC' if ref.synthetic else ''}"
    audit.record(session, user=admin, action="import", object_type="reference", object_id=ref.id,
                 detail=detail)  # fmt: skip
    session.commit()
    flash(request, f"Reference {ref.version} imported from {name}; it is ready to activate.")
    return JSONResponse({"ok": True, "id": ref.id, "url": f"/admin/references/{ref.id}"}, 201)


@router.get("/references/{reference_id}")
def reference_page(request: Request, session: SessionDep, ref: ReferenceSetDep) -> Response:
    return render(
        request, "admin_reference.html", reference_view.reference_page(session, reference=ref)
    )


@router.get("/references/{reference_id}/export")
def reference_export(
    request: Request, session: SessionDep, admin: AdminUser, ref: ReferenceSetDep
) -> Response:
    path = reference_files.export_path(ref)
    if path is None:
        flash(request, "This reference has no file yet (not built).", "error")
        return _back(f"/admin/references/{ref.id}")
    audit.record(session, user=admin, action="export", object_type="reference", object_id=ref.id)
    session.commit()
    return FileResponse(
        path, media_type="application/octet-stream", filename=reference_files.export_name(ref)
    )


@router.post("/references/{reference_id}/activate")
def reference_activate(
    request: Request, session: SessionDep, admin: AdminUser, ref: ReferenceSetDep
) -> Response:
    """Activating re-scores every analysed patient recording against the new version, in the
    background (the page shows its progress; each score card says it is being re-scored)."""
    try:
        references.activate(session, reference=ref)
    except FormError as exc:
        session.rollback()
        flash(request, str(exc), "error")
        return _back(f"/admin/references/{ref.id}")
    audit.record(session, user=admin, action="activate", object_type="reference", object_id=ref.id)
    session.commit()
    _queue_rescore(request, ref, f"Reference {ref.version} is now active; ")
    return _back(f"/admin/references/{ref.id}")


def _queue_rescore(request: Request, ref: ReferenceSet, prefix: str = "") -> None:
    try:
        jobs.enqueue_rescore(reference_set_id=ref.id)
    except jobs.BROKER_ERRORS:
        flash(request, f"{prefix}the job queue is unreachable, so recordings are not re-scored "
              "yet: press “Re-score all recordings” once it is back.", "error")  # fmt: skip
        return
    flash(request, f"{prefix}every analysed recording is being re-scored against {ref.version} "
          "in the background (progress below).")  # fmt: skip


@router.post("/references/{reference_id}/rescore")
def reference_rescore(
    request: Request, session: SessionDep, admin: AdminUser, ref: ReferenceSetDep
) -> Response:
    if not ref.artifact_path:
        flash(request, "This reference has not been built yet.", "error")
        return _back(f"/admin/references/{ref.id}")
    audit.record(session, user=admin, action="rescore", object_type="reference", object_id=ref.id)
    session.commit()
    _queue_rescore(request, ref)
    return _back(f"/admin/references/{ref.id}")
