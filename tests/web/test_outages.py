"""Outages (issue 9): the broker down during an upload, the database restarted during a job, a
worker killed mid-job, slow uploads against a small pool, SIGTERM to ``bbt serve``, and
repeated re-score clicks.

The broker and database that go down are this test's own (a Redis and a PostgreSQL cluster on
free ports, started and stopped here), never the machine's.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from app.models import Recording, utcnow
from tests.conftest import PASSWORD, reset_settings

from .conftest import ROOT, WorkerProc, purge_queues, wait_status


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _clip(path: Path, seconds: float, shade: int = 200) -> Path:
    """Moving shapes, nobody in view (the analysis ends "no person" after the pose stage)."""
    import cv2
    import numpy as np

    out = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), 22.0, (320, 240))
    for i in range(round(22 * seconds)):
        img = np.full((240, 320, 3), shade, np.uint8)
        cv2.rectangle(img, (20 + i % 200, 60), (80 + i % 200, 120), (40, 90, 200), -1)
        out.write(img)
    out.release()
    return path


@pytest.fixture(scope="module")
def long_clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """20 s: a pose stage long enough to kill a worker or restart a database in."""
    return _clip(tmp_path_factory.mktemp("clips") / "long.mp4", 20.0)


class OwnRedis:
    def __init__(self, tmp: Path) -> None:
        self.port = _free_port()
        self.url = f"redis://127.0.0.1:{self.port}/0"
        self.tmp = tmp

    def start(self) -> None:
        subprocess.run(
            ["redis-server", "--port", str(self.port), "--save", "", "--appendonly", "no",
             "--daemonize", "yes", "--dir", str(self.tmp),
             "--pidfile", str(self.tmp / "redis.pid")],
            check=True, capture_output=True,
        )  # fmt: skip
        for _ in range(50):
            if self.ping():
                return
            time.sleep(0.1)
        raise RuntimeError("own redis did not start")

    def ping(self) -> bool:
        r = subprocess.run(
            ["redis-cli", "-p", str(self.port), "ping"], capture_output=True, text=True
        )
        return r.stdout.strip() == "PONG"

    def stop(self) -> None:
        subprocess.run(["redis-cli", "-p", str(self.port), "shutdown", "nosave"],
                       capture_output=True)  # fmt: skip
        for _ in range(50):
            if not self.ping():
                return
            time.sleep(0.1)


@pytest.fixture()
def own_redis(tmp_path: Path) -> Iterator[OwnRedis]:
    if shutil.which("redis-server") is None:
        pytest.skip("redis-server is not installed")
    r = OwnRedis(tmp_path)
    r.start()
    yield r
    r.stop()


@pytest.fixture()
def use_broker(web_env: dict[str, str]) -> Iterator[Callable[[str], dict[str, str]]]:
    """Point this process's app (and the workers it starts) at another broker (the database
    engine is kept: the ``db`` fixture's session is on it)."""
    from app.config import get_settings
    from worker.celery_app import celery_app, configure

    mp = pytest.MonkeyPatch()

    def use(url: str) -> dict[str, str]:
        mp.setenv("BBT_BROKER_URL", url)
        get_settings.cache_clear()
        configure(celery_app)
        return {**web_env, "BBT_BROKER_URL": url}

    yield use
    mp.undo()
    get_settings.cache_clear()
    configure(celery_app)


@pytest.fixture()
def spawn() -> Iterator[Callable[..., WorkerProc]]:
    """``spawn(env, name, **more_env)``: a ready worker subprocess, stopped at the end."""
    procs: list[WorkerProc] = []

    def start(env: dict[str, str], name: str, **extra: str) -> WorkerProc:
        w = WorkerProc({**env, **extra}, name)
        procs.append(w)
        w.wait_ready()
        return w

    yield start
    for w in procs:
        w.stop()


# ---- 1. reliable enqueueing --------------------------------------------------------------


@pytest.mark.slow
def test_upload_while_broker_down_is_kept_and_sent_when_back(
    db: Any,
    client: Any,
    upload: Any,
    blank_clip: Path,
    own_redis: OwnRedis,
    use_broker: Any,
    spawn: Any,
) -> None:
    env = use_broker(own_redis.url)
    own_redis.stop()
    t0 = time.monotonic()
    r = upload(blank_clip, send=True)
    assert r.status_code == 201, r.text
    assert time.monotonic() - t0 < 10
    body = r.json()
    assert body["queued"] is False and "when the job queue is back" in body["message"]
    rid = int(body["id"])
    db.expire_all()
    rec = db.get(Recording, rid)
    assert rec.status == "queued" and rec.task_id is None
    assert 'id="queue-waiting"' in client.get(f"/recordings/{rid}").text
    status = client.get(f"/api/recordings/{rid}/status").json()
    assert status["waiting_for_queue"] and "job queue is back" in status["label"]

    own_redis.start()
    worker = spawn(env, "sweeper", BBT_SWEEP_INTERVAL_S="1")
    back = time.monotonic()
    rec = wait_status(db, rid, ("failed", "done"), 90)
    assert rec.error_code == "no_person" and rec.task_id  # the sweeper sent it; it ran
    assert time.monotonic() - back < 60
    assert "sent 1 recording(s) that had no task" in worker.log.read_text()
    worker.stop()


def test_reference_build_while_broker_down_fails_plainly_and_keeps_members(
    db: Any, client: Any, auth: Any, tmp_path: Path, own_redis: OwnRedis, use_broker: Any
) -> None:
    """Build clicked with the broker down: a page that says so (not a 500), the reference row
    marked failed with the reason (not "building" forever), its members kept."""
    from app.models import ReferenceSet
    from app.services.demo import add_synthetic_healthy

    use_broker(own_redis.url)
    own_redis.stop()
    token = auth.login("admin")
    ids = add_synthetic_healthy(db, out_dir=tmp_path, subjects=2, seed=5, duration_s=22.0)
    db.commit()
    t0 = time.monotonic()
    r = client.post("/admin/references", data={"recording_id": [str(i) for i in ids],
                    "csrf_token": token}, follow_redirects=True)  # fmt: skip
    assert r.status_code == 200 and time.monotonic() - t0 < 15
    assert "job queue was unreachable" in r.text
    db.expire_all()
    ref = db.query(ReferenceSet).order_by(ReferenceSet.id.desc()).first()
    assert ref.status == "failed" and "build again" in (ref.error_reason or "")
    assert sorted(m.recording_id for m in ref.members) == sorted(ids)


def test_sweeper_sends_each_row_once_across_workers(
    db: Any, factory: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two sweepers at once (two sessions): row locks with SKIP LOCKED split the rows."""
    from app.db import get_sessionmaker
    from app.services import jobs

    old = utcnow() - dt.timedelta(minutes=1)
    rows = [factory("recording", status="queued", updated_at=old) for _ in range(4)]
    sent: list[int] = []
    monkeypatch.setattr(jobs, "send_analysis", lambda rid: sent.append(rid) or f"t-{rid}")
    first, second = get_sessionmaker()(), get_sessionmaker()()
    try:
        a = jobs.send_unsent(first, limit=2)  # holds its two rows' locks until commit
        b = jobs.send_unsent(second)
        first.commit()
        second.commit()
        c = jobs.send_unsent(first)
        first.commit()
    finally:
        first.close()
        second.close()
    assert len(a) == 2 and len(b) == 2 and not set(a) & set(b) and c == []
    assert sorted(sent) == sorted(r.id for r in rows)


def test_broker_down_retry_keeps_row_for_the_sweeper(
    db: Any, client: Any, auth: Any, factory: Any, own_redis: OwnRedis, use_broker: Any
) -> None:
    from tests.conftest import csrf

    use_broker(own_redis.url)
    own_redis.stop()
    rec = factory("recording", status="failed", error_code="x", error_reason="x")
    auth.login()
    r = client.post(f"/recordings/{rec.id}/retry", data={"csrf_token": csrf(client, "/patients")})
    assert r.status_code == 303
    db.expire_all()
    row = db.get(Recording, rec.id)
    assert row.status == "queued" and row.task_id is None


# ---- 2. database restarted during a job ---------------------------------------------------


class OwnPostgres:
    """A throwaway cluster (initdb) on a free port, run as the ``postgres`` user under root."""

    def __init__(self, tmp: Path) -> None:
        self.port = _free_port()
        self.dir = tmp / "pg"
        self.data = self.dir / "data"
        self.url = f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/postgres"

    def _run(self, *cmd: str) -> None:
        prefix = ["runuser", "-u", "postgres", "--"] if os.geteuid() == 0 else []
        subprocess.run([*prefix, *cmd], check=True, capture_output=True, cwd=self.dir)

    def init(self) -> None:
        self.dir.mkdir(parents=True)
        if os.geteuid() == 0:
            shutil.chown(self.dir, "postgres")
        self._run("initdb", "-D", str(self.data), "-A", "trust", "-U", "postgres")
        self.start()

    def start(self) -> None:
        opts = f"-p {self.port} -k {self.dir} -c listen_addresses=127.0.0.1"
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.dir / "log"), "-w", "-o", opts,
                  "start")  # fmt: skip

    def stop(self) -> None:
        self._run("pg_ctl", "-D", str(self.data), "-m", "fast", "-w", "stop")


@pytest.fixture()
def own_postgres() -> Iterator[OwnPostgres]:
    if shutil.which("initdb") is None or shutil.which("pg_ctl") is None:
        pytest.skip("PostgreSQL server binaries (initdb, pg_ctl) are not installed")
    if os.geteuid() == 0 and shutil.which("runuser") is None:
        pytest.skip("running as root without runuser: cannot start PostgreSQL")
    import tempfile

    # not under pytest's tmp folders: those are 0700 root, and the server runs as postgres
    top = Path(tempfile.mkdtemp(prefix="bbt-ownpg-"))
    top.chmod(0o755)
    pg = OwnPostgres(top)
    pg.init()
    yield pg
    with contextlib.suppress(subprocess.CalledProcessError):
        pg.stop()
    shutil.rmtree(top, ignore_errors=True)


def _login(c: Any, email: str) -> str:
    token = re.search(r'csrf-token" content="([^"]+)"', c.get("/login").text).group(1)
    r = c.post("/login", data={"email": email, "password": PASSWORD, "csrf_token": token})
    assert r.status_code == 303, r.text
    return re.search(r'csrf-token" content="([^"]+)"', c.get("/patients").text).group(1)


@pytest.mark.slow
def test_database_restart_during_job_retries_with_backoff(
    web_env: dict[str, str],
    own_postgres: OwnPostgres,
    long_clip: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    spawn: Any,
) -> None:
    from sqlalchemy import select
    from starlette.testclient import TestClient

    from app import migrate
    from app.db import session_scope
    from app.main import create_app
    from app.models import Patient, Visit
    from app.services.users import create_user

    env = {**web_env, "BBT_DATABASE_URL": own_postgres.url, "BBT_VAR_DIR": str(tmp_path)}
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    reset_settings()
    purge_queues(web_env)
    try:
        migrate.upgrade(own_postgres.url)
        with session_scope() as s:
            create_user(s, email="t@clinic.test", password=PASSWORD, role="therapist")
            patient = Patient(code="PG-1")
            s.add(patient)
            s.flush()
            s.add(Visit(patient_id=patient.id, date=dt.date(2026, 12, 1)))
            s.commit()
            vid = s.scalar(select(Visit.id))
        worker = spawn(env, "pgretry")
        with TestClient(create_app(), follow_redirects=False) as c:
            token = _login(c, "t@clinic.test")
            r = c.post(
                f"/visits/{vid}/recordings?hand=right&side=MI&filename=long.mp4",
                content=long_clip.read_bytes(),
                headers={"X-CSRF-Token": token},
            )
            assert r.status_code == 201, r.text
            rid = int(r.json()["id"])
        reset_settings()  # no pooled connection of ours survives the restart

        def status() -> Recording | None:
            with session_scope() as s:
                return s.get(Recording, rid)

        deadline = time.monotonic() + 90
        while (rec := status()) is None or rec.status != "pose":
            assert time.monotonic() < deadline, rec and rec.status
            time.sleep(0.3)
        own_postgres.stop()  # down long enough for the job's next progress write to fail
        time.sleep(3)
        own_postgres.start()
        reset_settings()
        deadline = time.monotonic() + 150
        while (rec := status()) is None or not rec.finished:
            assert time.monotonic() < deadline, rec and (rec.status, rec.stage)
            time.sleep(0.5)
        log = worker.log.read_text()
        worker.stop()
        assert "Retry in" in log, log[-3000:]
        assert rec.status == "failed" and rec.error_code == "no_person", rec.error_reason
        assert rec.attempts >= 2
    finally:
        reset_settings()


# ---- 3. a worker killed mid-job -----------------------------------------------------------


def test_lost_worker_shown_within_a_minute(
    db: Any, client: Any, auth: Any, factory: Any, web_env: dict[str, str]
) -> None:
    long_ago = utcnow() - dt.timedelta(seconds=90)
    lost = factory(
        "recording", status="pose", stage="pose 30 %", progress=0.3,
        heartbeat_at=long_ago, updated_at=long_ago,
    )  # fmt: skip
    live = factory(
        "recording", status="pose", stage="pose 30 %", progress=0.3,
        heartbeat_at=utcnow(), updated_at=long_ago,
    )  # fmt: skip
    auth.login()
    s = client.get(f"/api/recordings/{lost.id}/status").json()
    assert s["stale"] and s["label"] == "Worker lost, will resume"
    page = client.get(f"/recordings/{lost.id}").text
    assert 'id="worker-lost"' in page and 'id="retry"' in page
    s = client.get(f"/api/recordings/{live.id}/status").json()
    assert not s["stale"] and s["label"] == "Pose 30 %"
    assert 'id="worker-lost"' not in client.get(f"/recordings/{live.id}").text


def test_sweeper_requeues_lost_rows_only(db: Any, factory: Any) -> None:
    from worker import tasks

    long_ago = utcnow() - dt.timedelta(minutes=5)
    lost = factory("recording", status="pose", heartbeat_at=long_ago, updated_at=long_ago)
    live = factory("recording", status="pose", heartbeat_at=utcnow(), updated_at=long_ago)
    moving = factory("recording", status="pose", updated_at=utcnow())
    requeued, _sent = tasks.sweep()  # sends on this session's own queues
    assert requeued == [lost.id]
    db.expire_all()
    assert db.get(Recording, lost.id).status == "queued"
    assert db.get(Recording, lost.id).stage == "requeued"
    assert db.get(Recording, live.id).status == "pose"
    assert db.get(Recording, moving.id).status == "pose"


def test_lease_drops_a_second_copy_of_a_running_job(db: Any, factory: Any) -> None:
    from app.services import jobs

    rec = factory("recording", status="queued")
    assert jobs.claim_analysis(db, recording_id=rec.id, task_id="t1")
    db.commit()
    assert not jobs.claim_analysis(db, recording_id=rec.id, task_id="t2")  # t1 is running
    assert not jobs.claim_analysis(db, recording_id=rec.id, task_id="t1")  # t1 redelivered
    assert jobs.claim_analysis(db, recording_id=rec.id, task_id="t1", retry=True)  # its retry
    jobs.release_analysis(db, recording_id=rec.id, task_id="t1")
    db.commit()
    assert jobs.claim_analysis(db, recording_id=rec.id, task_id="t2")  # t1 let go
    db.commit()
    rec.status = "failed"
    db.commit()
    jobs.release_analysis(db, recording_id=rec.id, task_id="t2")
    db.commit()
    assert not jobs.claim_analysis(db, recording_id=rec.id, task_id="t2")  # a late copy


@pytest.mark.slow
def test_killed_worker_shows_lost_then_resumes(
    web_env: dict[str, str], client: Any, upload: Any, db: Any, long_clip: Path, spawn: Any
) -> None:
    purge_queues(web_env)
    doomed = spawn(web_env, "doomed")
    rid = int(upload(long_clip, send=True).json()["id"])
    wait_status(db, rid, ("pose",), 90)
    doomed.kill()
    killed = time.monotonic()
    while "Worker lost" not in (s := client.get(f"/api/recordings/{rid}/status").json())["label"]:
        assert time.monotonic() - killed < 60, s
        time.sleep(1)
    assert s["stale"] and s["status"] == "pose"
    rescuer = spawn(web_env, "rescuer", BBT_SWEEP_INTERVAL_S="1")
    rec = wait_status(db, rid, ("done", "failed"), 150)
    assert rec.error_code == "no_person", rec.error_reason
    assert rec.attempts == 2  # the redelivered message and the sweeper's resend ran it once
    rescuer.stop()


# ---- 4. uploads hold no connection while they stream ---------------------------------------


class _Server:
    def __init__(self, app: Any) -> None:
        import uvicorn

        self.port = _free_port()
        self.server = uvicorn.Server(
            uvicorn.Config(app, host="127.0.0.1", port=self.port, log_level="warning")
        )
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> str:
        self.thread.start()
        deadline = time.monotonic() + 20
        while not self.server.started:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        return f"http://127.0.0.1:{self.port}"

    def __exit__(self, *_: Any) -> None:
        self.server.should_exit = True
        self.thread.join(20)


def _idle_in_transaction(application_name: str) -> int:
    import psycopg

    from .conftest import PG_BASE

    with psycopg.connect(PG_BASE.replace("postgresql+psycopg", "postgresql")) as conn:
        row = conn.execute(
            "SELECT count(*) FROM pg_stat_activity"
            " WHERE application_name = %s AND state = 'idle in transaction'",
            (application_name,),
        ).fetchone()
    return int(row[0]) if row else 0


@pytest.mark.slow
def test_slow_uploads_hold_no_database_connection(
    web_env: dict[str, str],
    db: Any,
    factory: Any,
    auth: Any,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from app.main import create_app

    user = auth.make_user("therapist")
    visit = factory("visit")
    clips = [_clip(tmp_path / f"c{i}.mp4", 4.0, shade=120 + 20 * i) for i in range(4)]
    db.close()  # its connection goes back before the engine is replaced by a small one
    app_name = f"bbt-slow-uploads-{os.getpid()}"
    monkeypatch.setenv(
        "BBT_DATABASE_URL", f"{web_env['BBT_DATABASE_URL']}&application_name={app_name}"
    )
    monkeypatch.setenv("BBT_DB_POOL_SIZE", "2")
    monkeypatch.setenv("BBT_DB_MAX_OVERFLOW", "0")
    monkeypatch.setenv("BBT_DB_POOL_TIMEOUT_S", "3")
    reset_settings()
    try:
        with _Server(create_app()) as base:
            cookies = httpx.Client(base_url=base, timeout=30)
            token = _login(cookies, user.email)

            def slow_body(data: bytes) -> Iterator[bytes]:
                step = len(data) // 16 + 1
                for i in range(0, len(data), step):
                    yield data[i : i + step]
                    time.sleep(0.5)  # ~8 s per upload

            results: list[int] = []

            def post(clip: Path) -> None:
                with httpx.Client(base_url=base, cookies=cookies.cookies, timeout=60) as c:
                    r = c.post(
                        f"/visits/{visit.id}/recordings?hand=right&filename={clip.name}",
                        content=slow_body(clip.read_bytes()),
                        headers={"X-CSRF-Token": token},
                    )
                    results.append(r.status_code)

            with monkeypatch.context() as mp:
                from app.services import jobs

                mp.setattr(jobs, "enqueue_analysis", lambda *a, **k: "not-sent")
                threads = [threading.Thread(target=post, args=(c,)) for c in clips]
                for t in threads:
                    t.start()
                time.sleep(2)  # every upload is streaming now
                pages, idle = [], []
                for _ in range(3):
                    idle.append(_idle_in_transaction(app_name))
                    t0 = time.monotonic()
                    pages.append((cookies.get("/patients").status_code, time.monotonic() - t0))
                for t in threads:
                    t.join(60)
            cookies.close()
    finally:
        reset_settings()
    assert max(idle) == 0, idle  # before: one connection idle in transaction per upload
    assert all(code == 200 and took < 2.5 for code, took in pages), pages
    assert results == [201] * 4, results


# ---- 5. SIGTERM / SIGINT to `bbt serve` ---------------------------------------------------


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and b"celery" in (stat.parent / "cmdline").read_bytes():
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_to_serve_stops_its_worker(tmp_path: Path, sig: signal.Signals) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("BBT_")}
    env.update({"BBT_VAR_DIR": str(tmp_path / "var"), "BBT_PASSWORD_TIME_COST": "1",
                "BBT_PASSWORD_MEMORY_KIB": "1024"})  # fmt: skip
    port = _free_port()
    log = (tmp_path / "serve.log").open("wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--port", str(port)],
        env=env, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 90
        workers: list[int] = []
        while not workers:
            assert time.monotonic() < deadline, (tmp_path / "serve.log").read_text()[-3000:]
            try:
                h = httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=5).json()
                if h["workers"]["count"]:
                    workers = _children(proc.pid)
            except httpx.TransportError:
                pass
            time.sleep(0.5)
        proc.send_signal(sig)  # to bbt serve only, as systemd / docker stop do
        assert proc.wait(60) == 0
        deadline = time.monotonic() + 10
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(_alive(w) for w in workers), "the worker outlived bbt serve"
    finally:
        for w in workers if "workers" in locals() else []:
            if _alive(w):
                os.kill(w, signal.SIGKILL)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        log.close()


# ---- 6. re-score: deduped, on its own queue ----------------------------------------------


def _queue_len(env: dict[str, str], name: str) -> int:
    import redis

    return int(redis.Redis.from_url(env["BBT_BROKER_URL"]).llen(f"{env['BBT_QUEUE_PREFIX']}{name}"))


def test_rescore_clicks_deduped_on_own_queue(
    web_env: dict[str, str],
    db: Any,
    client: Any,
    auth: Any,
    factory: Any,
    active_reference: Any,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from tests.conftest import csrf
    from worker import jobs as job_bodies
    from worker import tasks

    purge_queues(web_env)
    recs = [factory("recording", status="done", artifact_dir=f"analyses/{i}") for i in range(3)]
    auth.login("admin")
    token = csrf(client, "/patients")
    for _ in range(5):
        r = client.post(
            f"/admin/references/{active_reference.id}/rescore", data={"csrf_token": token}
        )
        assert r.status_code == 303
    assert _queue_len(web_env, "rescore") == 1  # one pending fan-out, not five
    assert _queue_len(web_env, "default") == 0

    assert tasks.rescore_all_task(active_reference.id) == 3  # the fan-out starts
    assert tasks.rescore_all_task(active_reference.id) == 0  # those three are still queued
    assert _queue_len(web_env, "rescore") == 4 and _queue_len(web_env, "default") == 0
    monkeypatch.setattr(job_bodies, "run_scoring", lambda rid, ref: "scored")
    assert tasks.score_task(recs[0].id, active_reference.id) == "scored"  # its marker goes
    assert tasks.rescore_all_task(active_reference.id) == 1
    purge_queues(web_env)


def test_rescore_queue_is_declared_and_consumed() -> None:
    from app.commands.serve import worker_command
    from app.config import get_settings
    from worker.celery_app import celery_app

    s = get_settings()
    names = {q.name for q in celery_app.conf.task_queues}
    assert s.queue("rescore") in names
    assert celery_app.conf.task_create_missing_queues is False
    assert s.queue("rescore") in worker_command()[worker_command().index("-Q") + 1].split(",")
    compose = (ROOT / "docker-compose.yml").read_text()
    active = "\n".join(ln for ln in compose.splitlines() if not ln.lstrip().startswith("#"))
    consumed = {q for m in re.findall(r'"-Q",\s*"([^"]+)"', active) for q in m.split(",")}
    assert {"default", "rescore"} <= consumed


def test_unknown_queue_still_refused() -> None:
    from celery.exceptions import QueueNotFound

    from worker.celery_app import celery_app

    with pytest.raises(QueueNotFound):
        celery_app.send_task("bbt.score_recording", args=(1, 1), queue="no-such-queue")


@pytest.mark.slow
def test_upload_does_not_wait_behind_rescore_backlog(
    web_env: dict[str, str], db: Any, upload: Any, blank_clip: Path, spawn: Any
) -> None:
    from app.services import jobs

    purge_queues(web_env)
    for _ in range(1500):  # scores of nothing: each is a few database round trips
        jobs._send(jobs.SCORE, (0, 0), jobs.RESCORE_QUEUE)
    worker = spawn(web_env, "fair")
    rid = int(upload(blank_clip, send=True).json()["id"])
    wait_status(db, rid, ("calibrating", "pose", "failed", "done"), 60)
    assert _queue_len(web_env, "rescore") > 500  # the upload started long before the backlog
    wait_status(db, rid, ("failed", "done"), 90)
    worker.stop()
    purge_queues(web_env)
