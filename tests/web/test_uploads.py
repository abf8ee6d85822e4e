"""Uploads: streamed to disk, hashed, duplicates noticed; bad files refused cleanly."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import func, select

from app.models import Recording


@pytest.fixture()
def visit_url(auth: Any, factory: Any, monkeypatch: pytest.MonkeyPatch) -> tuple[str, str]:
    from app.services import jobs

    def fake_enqueue(session: Any, *, recording: Recording) -> str:
        recording.task_id = "task-id"
        return "task-id"

    monkeypatch.setattr(jobs, "enqueue_analysis", fake_enqueue)
    token = auth.login()
    visit = factory("visit")
    return f"/visits/{visit.id}/recordings", token


def _post(client: Any, url: str, token: str, body: Any, **params: str) -> Any:
    q = "&".join(
        f"{k}={v}"
        for k, v in {
            "hand": "right",
            "side": "MI",
            "block_count": "31",
            "filename": "clip.mp4",
            **params,
        }.items()
    )
    return client.post(
        f"{url}?{q}",
        content=body,
        headers={"X-CSRF-Token": token, "Content-Type": "application/octet-stream"},
    )


def _nothing_half_written(db: Any, media_root: Path) -> None:
    assert list((media_root / "tmp").iterdir()) == []


def test_good_upload_streams_hashes_and_queues(
    client: Any, db: Any, visit_url: tuple[str, str], blank_clip: Path
) -> None:
    from app.config import get_settings

    url, token = visit_url
    data = blank_clip.read_bytes()

    def chunks():  # type: ignore[no-untyped-def]
        for i in range(0, len(data), 4096):
            yield data[i : i + 4096]

    r = _post(client, url, token, chunks())
    assert r.status_code == 201, r.text
    rec = db.get(Recording, r.json()["id"])
    assert rec.status == "queued" and rec.task_id == "task-id"
    assert rec.video_sha256 == hashlib.sha256(data).hexdigest()
    assert rec.size_bytes == len(data) and rec.block_count == 31 and rec.side == "MI"
    stored = get_settings().media_root / rec.video_path
    assert stored.read_bytes() == data
    assert rec.media["width"] == 320
    _nothing_half_written(db, get_settings().media_root)
    # the same file again is noticed
    r = _post(client, url, token, data)
    assert r.status_code == 409
    assert "already uploaded" in r.json()["error"] and r.json()["existing_url"]
    assert db.scalar(select(func.count(Recording.id))) == 1


@pytest.mark.parametrize(
    ("kind", "status", "message"),
    [
        ("empty", 400, "empty"),
        ("not_video", 422, "not a video"),
        ("truncated", 422, "video"),
        ("too_big", 413, "limit"),
    ],
)
def test_bad_uploads(
    kind: str,
    status: int,
    message: str,
    client: Any,
    db: Any,
    visit_url: tuple[str, str],
    blank_clip: Path,
) -> None:
    from app.config import get_settings

    url, token = visit_url
    data = blank_clip.read_bytes()
    body = {
        "empty": b"",
        "not_video": b"%PDF-1.4 this is a pdf, not a video\n" * 50,
        "truncated": data[: len(data) // 3],
        "too_big": (b"\0" * 1024 * 1024 for _ in range(25)),  # 25 MB streamed, limit 20 MB
    }[kind]
    r = _post(client, url, token, body)
    assert r.status_code == status, r.text
    assert message in r.json()["error"]
    assert db.scalar(select(func.count(Recording.id))) == 0
    _nothing_half_written(db, get_settings().media_root)
    assert not list((get_settings().media_root / "videos").glob("*"))
    assert client.get("/healthz").json()["db"]["ok"]
    assert client.get("/patients").status_code == 200


def test_declared_length_over_limit_refused_before_reading(
    client: Any, visit_url: tuple[str, str]
) -> None:
    url, token = visit_url
    r = client.post(
        f"{url}?hand=right",
        content=b"x",
        headers={"X-CSRF-Token": token, "Content-Length": str(10**10)},
    )
    assert r.status_code == 413


def test_bad_metadata(client: Any, visit_url: tuple[str, str], blank_clip: Path) -> None:
    url, token = visit_url
    r = _post(client, url, token, blank_clip.read_bytes(), hand="both")
    assert r.status_code == 400 and "hand" in r.json()["error"]
    r = _post(client, url, token, blank_clip.read_bytes(), block_count="many")
    assert r.status_code == 400 and "whole number" in r.json()["error"]


def test_interrupted_upload_leaves_nothing(
    client: Any, db: Any, visit_url: tuple[str, str], blank_clip: Path
) -> None:
    from starlette.requests import ClientDisconnect

    from app.config import get_settings

    url, token = visit_url

    def dying():  # type: ignore[no-untyped-def]
        yield blank_clip.read_bytes()[:5000]
        raise ClientDisconnect()

    try:
        r = _post(client, url, token, dying())
        assert r.status_code == 400
    except ClientDisconnect:
        pass  # the test client may surface the client's own error instead of an answer
    assert db.scalar(select(func.count(Recording.id))) == 0
    _nothing_half_written(db, get_settings().media_root)
    assert client.get("/patients").status_code == 200


def test_delete_recording(
    client: Any, db: Any, visit_url: tuple[str, str], blank_clip: Path
) -> None:
    from app.config import get_settings
    from app.models import AuditEvent

    url, token = visit_url
    rid = _post(client, url, token, blank_clip.read_bytes()).json()["id"]
    video = get_settings().media_root / db.get(Recording, rid).video_path
    assert video.is_file()
    r = client.post(f"/recordings/{rid}/delete", data={"csrf_token": token})
    assert r.status_code == 303 and r.headers["location"].startswith("/visits/")
    db.expire_all()
    assert db.get(Recording, rid) is None and not video.exists()
    assert db.scalar(select(AuditEvent).where(AuditEvent.action == "delete")) is not None
