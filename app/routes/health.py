"""``GET /healthz``: the state of the database, the broker and the workers (no login, no data)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse
from sqlalchemy import text

from app.deps import SessionDep
from app.services import jobs

router = APIRouter()


@router.get("/healthz")
def healthz(session: SessionDep) -> JSONResponse:
    try:
        session.execute(text("SELECT 1"))
        db: dict[str, object] = {"ok": True}
    except Exception as exc:
        db = {"ok": False, "error": type(exc).__name__}
    broker = jobs.broker_state()
    workers = jobs.worker_state()
    ok = db["ok"] and broker["ok"]
    body = {"status": "ok" if ok else "degraded", "db": db, "broker": broker, "workers": workers}
    return JSONResponse(body, status_code=200 if ok else 503)
