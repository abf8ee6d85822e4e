"""Web fixtures: a PostgreSQL schema and Redis db of this run's own, the app, roles, a worker.

The whole session runs in the schema ``web_<pid>`` of the ``test`` database (migrated from
empty with Alembic) and on Redis db 13 with queue names prefixed ``webtest<pid>-``, so parallel
runs and other engineers' stacks never see each other. Every test starts from empty tables.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

PG_BASE = os.environ.get("BBT_TEST_PG", "postgresql+psycopg://postgres@127.0.0.1:5432/test")
REDIS = os.environ.get("BBT_TEST_REDIS", "redis://127.0.0.1:6379/13")
ROOT = Path(__file__).resolve().parents[2]
PASSWORD = "correct horse battery"
CSRF_RE = re.compile(r'name="csrf-token" content="([^"]+)"')


def pytest_configure(config: pytest.Config) -> None:
    # starlette's TestClient warns that it wants httpx2; not our code.
    config.addinivalue_line("filterwarnings", "ignore::DeprecationWarning:starlette.*")
    config.addinivalue_line("filterwarnings", "ignore:.*httpx2.*")


def _pg_url(schema: str) -> str:
    return f"{PG_BASE}?options=-csearch_path%3D{schema}"


def _reset_caches() -> None:
    from app.config import get_settings
    from app.db import reset_caches

    get_settings.cache_clear()
    reset_caches()


@pytest.fixture(scope="session")
def web_env(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, str]]:
    """Environment of this test session (also given to worker subprocesses)."""
    import psycopg

    schema = f"web_{os.getpid()}"
    dsn = PG_BASE.replace("postgresql+psycopg", "postgresql")
    with psycopg.connect(dsn, autocommit=True) as conn:
        conn.execute(f"DROP SCHEMA IF EXISTS {schema} CASCADE")
        conn.execute(f"CREATE SCHEMA {schema}")
    var = tmp_path_factory.mktemp("var")
    env = {
        "BBT_ENVIRONMENT": "test",
        "BBT_SECRET_KEY": "test-secret-not-for-production",
        "BBT_DATABASE_URL": _pg_url(schema),
        "BBT_BROKER_URL": REDIS,
        "BBT_QUEUE_PREFIX": f"webtest{os.getpid()}-",
        "BBT_VAR_DIR": str(var),
        "BBT_POSE_WORKERS": "1",
        "BBT_BROKER_VISIBILITY_TIMEOUT_S": "6",
        "BBT_BROKER_RESTORE_INTERVAL_S": "2",
        "BBT_MAX_UPLOAD_MB": "20",
        "BBT_PASSWORD_TIME_COST": "1",
        "BBT_PASSWORD_MEMORY_KIB": "1024",
    }
    mp = pytest.MonkeyPatch()
    for k, v in env.items():
        mp.setenv(k, v)
    _reset_caches()
    from app import migrate
    from worker.celery_app import celery_app, configure

    migrate.upgrade(env["BBT_DATABASE_URL"])
    configure(celery_app)
    yield env
    _reset_caches()
    mp.undo()
    _reset_caches()
    with psycopg.connect(dsn, autocommit=True) as conn:
        conn.execute(f"DROP SCHEMA IF EXISTS {schema} CASCADE")


@pytest.fixture()
def db(web_env: dict[str, str]) -> Iterator[Any]:
    """A session on freshly emptied tables."""
    import shutil

    from sqlalchemy import text

    from app.config import get_settings
    from app.db import get_engine, get_sessionmaker
    from app.models import Base

    names = ", ".join(t.name for t in Base.metadata.sorted_tables)
    with get_engine().begin() as conn:
        conn.execute(text(f"TRUNCATE {names} RESTART IDENTITY CASCADE"))
    settings = get_settings()
    shutil.rmtree(settings.media_root, ignore_errors=True)
    settings.ensure_dirs()
    session = get_sessionmaker()()
    yield session
    session.close()


@pytest.fixture()
def app(db: Any) -> Any:
    from app.main import create_app

    return create_app()


@pytest.fixture()
def client(app: Any) -> Iterator[Any]:
    from starlette.testclient import TestClient

    with TestClient(app, follow_redirects=False) as c:
        yield c


def csrf(client: Any, path: str = "/login") -> str:
    m = CSRF_RE.search(client.get(path).text)
    assert m, "no csrf token on the page"
    return m.group(1)


@dataclass
class Auth:
    client: Any
    db: Any

    def make_user(self, role: str, email: str | None = None) -> Any:
        from app.services.users import create_user

        user = create_user(
            self.db, email=email or f"{role}@clinic.test", password=PASSWORD, role=role
        )
        self.db.commit()
        return user

    def login(self, role: str = "therapist") -> str:
        """Log in as a new user of ``role``; returns the session's CSRF token."""
        user = self.make_user(role)
        token = csrf(self.client)
        r = self.client.post(
            "/login", data={"email": user.email, "password": PASSWORD, "csrf_token": token}
        )
        assert r.status_code == 303, r.text
        return csrf(self.client, "/patients")


@pytest.fixture()
def auth(client: Any, db: Any) -> Auth:
    return Auth(client, db)


@pytest.fixture()
def factory(db: Any) -> Callable[..., Any]:
    """``factory("patient"|"visit"|"recording", **fields)`` adds and commits one row."""
    import datetime as dt

    from app.models import HealthySubject, Patient, Recording, Visit

    counter = {"n": 0}

    def make(kind: str, **kw: Any) -> Any:
        counter["n"] += 1
        n = counter["n"]
        if kind == "patient":
            row: Any = Patient(code=kw.pop("code", f"P{n:04d}"), **kw)
        elif kind == "visit":
            patient = kw.pop("patient", None) or make("patient")
            row = Visit(
                patient_id=patient.id, date=kw.pop("date", dt.date(2026, 1, n % 28 + 1)), **kw
            )
        elif kind == "healthy":
            row = HealthySubject(code=kw.pop("code", f"H{n:03d}"), **kw)
        elif kind == "recording":
            visit = kw.pop("visit", None)
            if visit is None and "healthy_subject_id" not in kw:
                visit = make("visit")
            row = Recording(
                visit_id=visit.id if visit else None, hand=kw.pop("hand", "right"), **kw
            )
        else:
            raise ValueError(kind)
        db.add(row)
        db.commit()
        return row

    return make


# ---- media -------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def blank_clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 4 s, 320×240 clip of moving shapes and nobody in view (made here, no media needed)."""
    import cv2
    import numpy as np

    path = tmp_path_factory.mktemp("clips") / "nobody.mp4"
    out = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), 22.0, (320, 240))
    for i in range(88):
        img = np.full((240, 320, 3), 200, np.uint8)
        cv2.rectangle(img, (20 + i, 60), (80 + i, 120), (40, 90, 200), -1)
        out.write(img)
    out.release()
    return path


@pytest.fixture(scope="session")
def person_clip(media_dir: Path) -> Path:
    return media_dir / "upper_body_thumbs_up_720p.mp4"


# ---- a real Celery worker ----------------------------------------------------------------


class WorkerProc:
    """A Celery worker subprocess on this session's Redis queues."""

    def __init__(self, env: dict[str, str], name: str) -> None:
        from app.commands.serve import worker_command

        full = {**os.environ, **env, "PYTHONUNBUFFERED": "1"}
        cmd = [*worker_command(1), "-n", f"{name}@%h", "--loglevel", "INFO"]
        self.log = Path(env["BBT_VAR_DIR"]) / f"{name}-{time.monotonic_ns()}.log"
        self._fh = self.log.open("wb")
        self.proc = subprocess.Popen(
            cmd,
            env=full,
            cwd=ROOT,
            stdout=self._fh,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        self.name = name

    def wait_ready(self, timeout: float = 60) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"worker exited: {self.log.read_text()[-2000:]}")
            if b"ready." in self.log.read_bytes():
                return
            time.sleep(0.3)
        raise TimeoutError(f"worker not ready: {self.log.read_text()[-2000:]}")

    def kill(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.kill()
        self._fh.close()


@pytest.fixture()
def start_worker(web_env: dict[str, str]) -> Iterator[Callable[[str], WorkerProc]]:
    procs: list[WorkerProc] = []

    def start(name: str = "w1") -> WorkerProc:
        w = WorkerProc(web_env, name)
        procs.append(w)
        w.wait_ready()
        return w

    yield start
    for w in procs:
        w.stop()


def wait_status(db: Any, recording_id: int, statuses: tuple[str, ...], timeout: float) -> Any:
    from app.models import Recording

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        db.expire_all()
        rec = db.get(Recording, recording_id)
        if rec is not None and rec.status in statuses:
            return rec
        time.sleep(0.5)
    db.expire_all()
    rec = db.get(Recording, recording_id)
    raise AssertionError(f"recording {recording_id} stuck in {rec.status if rec else None}")


def purge_queues(env: dict[str, str]) -> None:
    import redis

    r = redis.Redis.from_url(env["BBT_BROKER_URL"])
    for key in r.scan_iter(f"{env['BBT_QUEUE_PREFIX']}*"):
        r.delete(key)
    r.delete("unacked", "unacked_index")


__all__ = ["PASSWORD", "Auth", "WorkerProc", "csrf", "purge_queues", "sys", "wait_status"]


# ---- a synthetic healthy reference, built once per session ----------------------------


@pytest.fixture(scope="session")
def synthetic_reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A saved reference built from 4 synthetic healthy subjects (+ healthy_angles.npz)."""
    import csv

    from worker.jobs import save_healthy_angles
    from worker.pipeline import artifacts, reference, synth

    out = tmp_path_factory.mktemp("reference")
    manifest = synth.write_synthetic_set(
        out / "healthy", 4, "healthy", 0.0, 5, duration_s=20.0, plot=False
    )
    with manifest.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    pairs = [
        (
            reference.ReferenceMember(r["subject_id"], r["folder"], synthetic=True),
            artifacts.read_angles(manifest.parent / r["folder"]),
        )
        for r in rows
    ]
    ref = reference.build_reference(pairs, reference.ReferenceParams(), None, "R-SYN-TEST")
    reference.save_reference(ref, out / "reference")
    save_healthy_angles(out / "healthy_angles.npz", [t for _, t in pairs])
    return out / "reference"


@pytest.fixture()
def active_reference(db: Any, synthetic_reference: Path) -> Any:
    """An active ReferenceSet row pointing at the session's synthetic reference."""
    from app.models import ReferenceSet

    ref = ReferenceSet(
        version="R-SYN-TEST",
        status="active",
        synthetic=True,
        artifact_path=str(synthetic_reference),
        baseline_b=16.0,
        explained_variance={"ratio": [0.5, 0.2, 0.1]},
    )
    db.add(ref)
    db.commit()
    return ref
