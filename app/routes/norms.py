"""Admin → Norms: the published BBT norm tables the report compares block counts with, pasted
by an admin from the clinic's copy of the cited articles (``app.norms``; none ship)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import RedirectResponse, Response

from app import norms
from app.deps import AdminUser, CsrfDep, FormDep, SessionDep, SettingsDep
from app.services import audit
from app.templating import flash, render

router = APIRouter(prefix="/admin", dependencies=[CsrfDep])


def _page(
    request: Request, table: tuple[norms.Norm, ...], text: str, status: int = 200
) -> Response:
    return render(request, "admin_norms.html", {
        "table": table, "csv": text, "columns": norms.COLUMNS, "sources": norms.SOURCES,
        "citations": norms.CITATIONS,
    }, status_code=status)  # fmt: skip


@router.get("/norms")
def norms_page(request: Request, settings: SettingsDep, admin: AdminUser) -> Response:
    table = norms.loaded_table(settings.var_dir)
    return _page(request, table, norms.as_csv(table) if table else "")


@router.post("/norms")
def norms_save(
    request: Request, session: SessionDep, settings: SettingsDep, admin: AdminUser, form: FormDep
) -> Response:
    """Every row is checked first (``norms.read_table``); a wrong table changes nothing."""
    text = str(form.get("table") or "")
    try:
        table = norms.store(settings.var_dir, text)
    except ValueError as exc:
        flash(request, f"Nothing saved: {exc}", "error")
        return _page(request, norms.loaded_table(settings.var_dir), text, 400)  # kept to fix
    audit.record(session, user=admin, action="import", object_type="norms",
                 detail=f"{len(table)} rows")  # fmt: skip
    session.commit()
    flash(request, f"Saved {len(table)} norm rows; reports compare block counts with them.")
    return RedirectResponse("/admin/norms", status_code=303)
