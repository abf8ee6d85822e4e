"""With a real Celery worker on the real Redis: upload → processed → score on the page;
a worker killed mid-job loses nothing; the embedded default (`bbt serve`) end to end."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

from app.models import Recording

from .conftest import ROOT, purge_queues, wait_status

pytestmark = pytest.mark.slow


def _upload(upload: Any, clip: Path) -> int:
    r = upload(clip, send=True, block_count=40)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def test_queue_carries_failure_reason_to_page(
    web_env: dict[str, str],
    client: Any,
    upload: Any,
    db: Any,
    blank_clip: Path,
    start_worker: Any,
) -> None:
    purge_queues(web_env)
    start_worker("w1")
    rid = _upload(upload, blank_clip)
    wait_status(db, rid, ("failed",), 90)
    assert "No person was found" in client.get(f"/recordings/{rid}").text
    health = client.get("/healthz").json()
    assert health["workers"]["count"] >= 1 and health["broker"]["transport"] == "redis"


@pytest.mark.media
def test_upload_processed_and_scored(
    web_env: dict[str, str],
    client: Any,
    upload: Any,
    db: Any,
    person_clip: Path,
    start_worker: Any,
    stand_in_reference: Any,
) -> None:
    purge_queues(web_env)
    start_worker("w1")
    rid = _upload(upload, person_clip)
    statuses = set()
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:
        s = client.get(f"/api/recordings/{rid}/status").json()
        statuses.add(s["status"])
        if s["finished"]:
            break
        time.sleep(0.3)
    assert s["status"] == "done", s
    assert "pose" in statuses
    page = client.get(f"/recordings/{rid}").text
    assert 'id="score-value"' in page and "R-STAND-IN" in page and "umap-plot" in page


@pytest.mark.media
def test_killed_worker_job_completes_on_retry(
    web_env: dict[str, str],
    client: Any,
    upload: Any,
    db: Any,
    person_clip: Path,
    start_worker: Any,
) -> None:
    purge_queues(web_env)
    first = start_worker("doomed")
    rid = _upload(upload, person_clip)
    wait_status(db, rid, ("pose",), 90)
    first.kill()  # SIGKILL mid-job: the message was never acknowledged
    db.expire_all()
    assert db.get(Recording, rid).status == "pose"
    start_worker("rescuer")  # redelivered after the visibility timeout
    rec = wait_status(db, rid, ("done", "failed"), 180)
    assert rec.status == "done", rec.error_reason
    assert rec.attempts == 2
    assert rec.angle_series is not None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_embedded_default_serve(tmp_path: Path, blank_clip: Path) -> None:
    """`bbt serve` with no configuration: SQLite, ./var media, filesystem broker, one worker."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("BBT_")}
    env.update(
        {
            "BBT_VAR_DIR": str(tmp_path / "var"),
            "BBT_POSE_WORKERS": "1",
            "BBT_PASSWORD_TIME_COST": "1",
            "BBT_PASSWORD_MEMORY_KIB": "1024",
        }
    )
    port = _free_port()
    log = (tmp_path / "serve.log").open("wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--port", str(port)],
        env=env,
        cwd=ROOT,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        password = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and password is None:
            m = re.search(rb"password is in\s+(\S+)", (tmp_path / "serve.log").read_bytes())
            password = Path(m.group(1).decode()).read_text().strip() if m else None
            time.sleep(0.3)
        assert password, (tmp_path / "serve.log").read_text()
        assert password not in (tmp_path / "serve.log").read_text()  # a 0600 file, not the log
        with httpx.Client(base_url=base, timeout=30) as c:
            for _ in range(100):
                try:
                    h = c.get("/healthz").json()
                    if h["workers"]["count"]:
                        break
                except httpx.TransportError:
                    pass
                time.sleep(0.5)
            assert h["db"]["ok"] and h["broker"]["transport"] == "filesystem"
            assert h["workers"]["count"] == 1
            token = re.search(r'csrf-token" content="([^"]+)"', c.get("/login").text).group(1)
            r = c.post(
                "/login",
                data={"email": "admin@localhost", "password": password, "csrf_token": token},
            )
            assert r.headers["location"] == "/account/password"  # one-time: changed first
            token = re.search(r'csrf-token" content="([^"]+)"', c.get(r.headers["location"]).text)
            new = "embedded first admin 2026"
            r = c.post("/account/password", data={"current_password": password, "new_password":
                       new, "confirm_password": new, "csrf_token": token.group(1)})  # fmt: skip
            assert r.status_code == 303
            token = re.search(r'csrf-token" content="([^"]+)"', c.get("/patients").text).group(1)
            r = c.post("/patients", data={"code": "EMB-1", "csrf_token": token})
            pid = int(r.headers["location"].rsplit("/", 1)[1])
            r = c.post(f"/patients/{pid}/visits", data={"date": "2026-12-01", "csrf_token": token})
            vid = int(r.headers["location"].rsplit("/", 1)[1])
            r = c.post(
                f"/visits/{vid}/recordings?hand=left&side=LI&filename=x.mp4",
                content=blank_clip.read_bytes(),
                headers={"X-CSRF-Token": token},
            )
            assert r.status_code == 201, r.text
            rid = r.json()["id"]
            for _ in range(120):
                s = c.get(f"/api/recordings/{rid}/status").json()
                if s["finished"]:
                    break
                time.sleep(0.5)
            assert s["status"] == "failed" and s["error_code"] == "no_person", s
        assert (tmp_path / "var" / "bbt.sqlite3").is_file()
    finally:
        os.killpg(proc.pid, 15)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)
        log.close()
