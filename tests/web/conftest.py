"""Web fixtures: a PostgreSQL schema and Redis db of this run's own, and real Celery workers.

The app, users, rows, clips and the synthetic reference are in ``tests/conftest.py``.

The whole session runs in the schema ``web_<pid>`` of the ``test`` database (migrated from
empty with Alembic) and on Redis db 13 with queue names prefixed ``webtest<pid>-``, so parallel
runs and other engineers' stacks never see each other. Every test starts from empty tables.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import PASSWORD, csrf, fresh_session, reset_settings

from .browser import live_server, page  # noqa: F401  (fixtures of every browser test)

PG_BASE = os.environ.get("BBT_TEST_PG", "postgresql+psycopg://postgres@127.0.0.1:5432/test")
REDIS = os.environ.get("BBT_TEST_REDIS", "redis://127.0.0.1:6379/13")
ROOT = Path(__file__).resolve().parents[2]


def _pg_url(schema: str) -> str:
    return f"{PG_BASE}?options=-csearch_path%3D{schema}"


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
    reset_settings()
    from app import migrate
    from worker.celery_app import celery_app, configure

    migrate.upgrade(env["BBT_DATABASE_URL"])
    configure(celery_app)
    yield env
    reset_settings()
    mp.undo()
    reset_settings()
    with psycopg.connect(dsn, autocommit=True) as conn:
        conn.execute(f"DROP SCHEMA IF EXISTS {schema} CASCADE")


@pytest.fixture()
def db(web_env: dict[str, str]) -> Iterator[Any]:
    """A session on freshly emptied tables."""

    from sqlalchemy import text

    from app.db import get_engine
    from app.models import Base

    names = ", ".join(t.name for t in Base.metadata.sorted_tables)
    with get_engine().begin() as conn:
        conn.execute(text(f"TRUNCATE {names} RESTART IDENTITY CASCADE"))
    yield from fresh_session()


# ---- media -------------------------------------------------------------------------------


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


__all__ = ["PASSWORD", "WorkerProc", "csrf", "purge_queues", "sys", "wait_status"]
