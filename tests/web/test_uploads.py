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


def test_delete_is_soft_and_an_admin_purges_after_retention(
    client: Any, db: Any, auth: Any, visit_url: tuple[str, str], blank_clip: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    from app.config import get_settings
    from app.models import INCLUDE_DELETED, AuditEvent

    url, token = visit_url
    data = blank_clip.read_bytes()
    rid = _post(client, url, token, data).json()["id"]
    media = get_settings().media_root
    video = media / db.get(Recording, rid).video_path
    folder, killed = media / "analyses" / str(rid), media / "analyses" / f"{rid}.tmp-1-2"
    folder.mkdir(parents=True)
    killed.mkdir()
    r = client.post(f"/recordings/{rid}/delete", data={"csrf_token": token})
    assert r.status_code == 303 and r.headers["location"].startswith("/visits/")
    visit_page = client.get(r.headers["location"]).text
    assert "restore it for 30 days" in visit_page and f"#{rid}<" not in visit_page
    assert client.get(f"/recordings/{rid}").status_code == 404
    db.expire_all()
    row = db.scalar(
        select(Recording).where(Recording.id == rid).execution_options(**{INCLUDE_DELETED: True})
    )
    assert row.deleted_at is not None and video.is_file() and folder.is_dir()
    event = db.scalar(select(AuditEvent).where(AuditEvent.action == "delete"))
    assert event.changes["before"]["block_count"] == 31
    assert client.get("/admin/recordings/deleted").status_code == 403  # therapists cannot purge
    # the same file may be uploaded again once the first is deleted: its own file, its own id
    again = _post(client, url, token, data)
    assert again.status_code == 201 and again.json()["id"] > rid
    token = auth.login("admin")
    page = client.get("/admin/recordings/deleted").text
    assert f'id="deleted-{rid}"' in page and f'id="purge-{rid}"' not in page
    r = client.post(f"/admin/recordings/{rid}/purge", data={"csrf_token": token})
    assert r.status_code == 303 and "can be purged from" in client.get(r.headers["location"]).text
    monkeypatch.setattr(get_settings(), "deleted_retention_days", 0)
    assert f'id="purge-{rid}"' in client.get("/admin/recordings/deleted").text
    r = client.post(f"/admin/recordings/{rid}/purge", data={"csrf_token": token})
    assert r.status_code == 303
    db.expire_all()
    gone = select(Recording).where(Recording.id == rid).execution_options(include_deleted=True)
    assert db.scalar(gone) is None
    assert not video.exists() and not folder.exists() and not killed.exists()
    assert (media / db.get(Recording, again.json()["id"]).video_path).is_file()  # not shared
    assert db.scalar(select(AuditEvent).where(AuditEvent.action == "purge")).object_id == rid
    again_purged = client.post(f"/admin/recordings/{rid}/purge", data={"csrf_token": token})
    assert again_purged.status_code == 404


def test_admin_restores_a_deleted_recording(
    client: Any, db: Any, auth: Any, visit_url: tuple[str, str], blank_clip: Path
) -> None:
    url, token = visit_url
    rid = _post(client, url, token, blank_clip.read_bytes()).json()["id"]
    client.post(f"/recordings/{rid}/delete", data={"csrf_token": token})
    token = auth.login("admin")
    r = client.post(f"/admin/recordings/{rid}/restore", data={"csrf_token": token})
    assert r.status_code == 303 and r.headers["location"] == f"/recordings/{rid}"
    assert client.get(f"/recordings/{rid}").status_code == 200


def test_same_file_uploaded_four_times_at_once(
    client: Any, db: Any, visit_url: tuple[str, str], blank_clip: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    """Four uploads of one file at the same moment, all past the "already uploaded?" look-up
    before any row exists: the database lets one in; the others get the usual 409."""
    import threading

    from app.config import get_settings
    from app.services import recordings

    url, token = visit_url
    data = blank_clip.read_bytes()
    barrier = threading.Barrier(4, timeout=30)
    real_probe = recordings.probe_upload

    def probe(stored: Any, *, settings: Any) -> dict[str, object]:
        barrier.wait()
        return real_probe(stored, settings=settings)

    monkeypatch.setattr(recordings, "probe_upload", probe)
    answers: list[Any] = []
    threads = [
        threading.Thread(target=lambda: answers.append(_post(client, url, token, data)))
        for _ in range(4)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    codes = sorted(a.status_code for a in answers)
    assert codes == [201, 409, 409, 409], [a.text for a in answers]
    rid = next(a.json()["id"] for a in answers if a.status_code == 201)
    for a in answers:
        if a.status_code == 409:
            assert "already uploaded" in a.json()["error"]
            assert a.json()["existing_url"] == f"/recordings/{rid}"
    assert db.scalar(select(func.count(Recording.id))) == 1
    videos = list((get_settings().media_root / "videos").iterdir())
    assert videos == [get_settings().media_root / db.get(Recording, rid).video_path]
    _nothing_half_written(db, get_settings().media_root)


def test_raw_h264_stream_gets_a_measured_duration_and_the_limit(
    client: Any, db: Any, visit_url: tuple[str, str], tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    """No container, so no stated duration: it is measured (PostgreSQL refuses NaN in a JSON
    column, and the length limit must hold); nothing is left behind when it is refused."""
    import math
    import shutil
    import subprocess

    from app.config import get_settings

    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        pytest.skip("ffmpeg not installed")
    from tests.clips import make_clip

    clip = make_clip(tmp_path / "clip.mp4", duration_s=4.0, fps=22.0)
    raw = tmp_path / "clip.h264"
    subprocess.run([ffmpeg, "-loglevel", "error", "-y", "-i", str(clip), "-c", "copy",
                    "-bsf:v", "h264_mp4toannexb", "-f", "h264", str(raw)], check=True)  # fmt: skip
    url, token = visit_url
    monkeypatch.setattr(get_settings(), "max_video_seconds", 2.0)
    r = _post(client, url, token, raw.read_bytes(), filename="clip.h264")
    assert r.status_code == 422 and "limit" in r.json()["error"]
    assert not list((get_settings().media_root / "videos").glob("*"))
    _nothing_half_written(db, get_settings().media_root)
    monkeypatch.setattr(get_settings(), "max_video_seconds", 300.0)
    r = _post(client, url, token, raw.read_bytes(), filename="clip.h264")
    assert r.status_code == 201, r.text
    media = db.get(Recording, r.json()["id"]).media
    assert media["duration_measured"] and math.isfinite(media["duration_s"])
    assert media["duration_s"] == pytest.approx(88 / media["fps"], abs=0.1)
