"""``bbt demo`` never touches a clinic's database: it writes a var dir of its own, which
``bbt serve --demo`` serves, and the demo refuses a database that holds real data."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.models import HealthySubject, Patient, Recording, ReferenceSet
from app.services.demo import DEMO_ENV
from tests.conftest import reset_settings


@contextmanager
def demo_switch(session: Session | None = None) -> Iterator[None]:
    """Let a command switch this process to the demo's var dir; switch back after (also the
    variables that were not set: a MonkeyPatch would leave those behind).

    ``session`` (the test's ``db``) is moved to the engine switched back to, and its old engine
    disposed: the switch only forgets that engine, and a connection the session opened on it
    afterwards would otherwise stay open until garbage collection (a ResourceWarning, or a
    lock held into a later test).
    """
    from app.db import get_engine

    saved = {key: os.environ.get(key) for key in DEMO_ENV}
    old = session.get_bind() if session is not None else None
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        reset_settings()
        if session is not None and old is not None:
            session.rollback()  # any connection back into the old pool, which dispose() closes
            session.bind = get_engine()
            old.dispose()
        from worker.celery_app import celery_app, configure

        configure(celery_app)  # back on this session's Redis queues


def _synthetic_rows(db: Any) -> int:
    return sum(
        db.scalar(select(func.count()).select_from(model).where(model.synthetic.is_(True))) or 0
        for model in (Patient, HealthySubject, Recording, ReferenceSet)
    )


def test_bbt_demo_leaves_a_real_clinic_untouched(
    web_env: dict[str, str], db: Any, auth: Any, client: Any, factory: Any,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    from app.cli import main
    from app.db import make_engine
    from app.services.demo import load_demo

    patient = factory("patient", code="REAL-001", birth_year=1961, sex="female")
    factory("recording", visit=factory("visit", patient=patient), side="MI")
    # the demo refuses this database outright, with a clear line
    with pytest.raises(ValueError, match=r"real data \(1 patients, 1 recordings\)"):
        load_demo(db, healthy_subjects=3, duration_s=8.0)
    db.rollback()

    with demo_switch(db):
        assert main(["demo", "--healthy", "3", "--seconds", "8"]) == 0
    out = capsys.readouterr().out
    demo_dir = Path(web_env["BBT_VAR_DIR"]).resolve() / "demo"
    assert f"own folder, {demo_dir}" in out and "bbt serve --demo" in out

    # the demo clinic is in its own SQLite file ...
    engine = make_engine(f"sqlite:///{demo_dir / 'bbt.sqlite3'}")
    with engine.connect() as conn:
        codes = set(conn.scalars(select(Patient.code)))
        active = conn.execute(select(ReferenceSet.synthetic).where(ReferenceSet.status == "active"))
        assert codes == {"SYN-P01", "SYN-P02"} and [r[0] for r in active] == [True]
    engine.dispose()
    assert (demo_dir / "media" / "demo").is_dir()

    # ... and the clinic's own database (PostgreSQL here) has nothing synthetic
    db.expire_all()
    assert [p.code for p in db.scalars(select(Patient))] == ["REAL-001"]
    assert db.scalar(select(func.count(ReferenceSet.id))) == 0
    assert _synthetic_rows(db) == 0
    auth.login("admin")
    patients = client.get("/patients").text
    assert "REAL-001" in patients and "SYNTHETIC" not in patients and "SYN-P0" not in patients
    report = client.get(f"/patients/{patient.id}/report")
    assert report.status_code == 200 and "SYNTHETIC" not in report.text
    refs = client.get("/admin/references").text
    assert "SYNTHETIC" not in refs and "No reference versions yet" in refs
    assert "SYNTHETIC" not in client.get("/admin/healthy").text


def test_serve_demo_switches_to_the_demo_var_dir(
    web_env: dict[str, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from app.cli import build_parser
    from app.commands import serve
    from app.config import get_settings

    seen: list[str] = []

    def bootstrap() -> None:  # `bbt serve` stops here: what would it have served?
        seen.append(get_settings().db_url)
        raise KeyboardInterrupt

    monkeypatch.setattr(serve, "bootstrap", bootstrap)
    monkeypatch.setattr(signal, "signal", lambda *_a: None)
    args = build_parser().parse_args(["serve", "--demo", "--no-worker"])
    before = {k: os.environ.get(k) for k in DEMO_ENV}
    assert get_settings().db_url.startswith("postgresql")
    with demo_switch():
        assert serve.run(args) == 0
        folder = Path(web_env["BBT_VAR_DIR"]).resolve() / "demo"
        s = get_settings()
        assert seen == [f"sqlite:///{folder / 'bbt.sqlite3'}"]
        assert s.db_url == f"sqlite:///{folder / 'bbt.sqlite3'}"
        assert s.embedded_broker and s.media_root == folder / "media"
        assert os.environ["BBT_DATABASE_URL"] == ""  # the worker `bbt serve` starts inherits it
    assert get_settings().db_url.startswith("postgresql")
    assert {k: os.environ.get(k) for k in DEMO_ENV} == before
