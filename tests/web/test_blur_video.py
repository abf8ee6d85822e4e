"""The per-upload choice "a face-blurred copy only": after the analysis the stored video is a
face-blurred copy, the original is gone, the row says so and stays consistent.

The clip: the first 3.5 s of ../shared/media/upper_body_thumbs_up_720p.mp4 (a frontal face),
at half size (640×360) to keep the test short.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import cv2
import pytest

from app import storage
from app.models import Recording
from app.services import analyses
from tests.clips import make_clip
from tests.pipeline.test_faces import FACE, first_frames, found
from worker import jobs
from worker.pipeline import decode, faces, video

FACE_HALF = faces.scale_box(FACE, 0.5)


@pytest.fixture(scope="module")
def face_clip(media_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    frames = [cv2.resize(f, (640, 360), interpolation=cv2.INTER_AREA)
              for f in first_frames(media_dir, 88)]  # fmt: skip
    path = tmp_path_factory.mktemp("blur") / "face.mp4"
    return make_clip(path, fps=25, size=(640, 360), frames=frames,
                     times_s=[i / 25 for i in range(88)])  # fmt: skip


def frames_of(path: Path, every: int = 8) -> list[Any]:
    info = video.probe(path, video.VideoParams(min_duration_s=0.0))
    vp = video.VideoParams(fps=info.fps, min_duration_s=0.0)
    return [f.rgb for f in decode.iter_frames(path, info, vp) if f.index % every == 0]


def test_upload_keeps_only_a_face_blurred_copy(
    upload: Any, client: Any, db: Any, face_clip: Path
) -> None:
    assert all(min(found(rgb, FACE_HALF).values()) >= 1 for rgb in frames_of(face_clip))  # raw
    r = upload(face_clip, blur_video="1")
    assert r.status_code == 201, r.text
    rid = int(r.json()["id"])
    rec = db.get(Recording, rid)
    original = storage.media_path(rec.video_path)
    assert original.is_file() and rec.media["blur_video"] is True
    assert "A face-blurred copy replaces the original" in client.get(f"/recordings/{rid}").text

    assert jobs.run_analysis(rid) == "done"
    db.expire_all()
    rec = db.get(Recording, rid)
    stored = storage.media_path(rec.video_path)
    assert not original.exists()  # the original is deleted
    assert stored.is_file() and stored.name == f"{rec.video_sha256}-{rid}.mp4"
    assert hashlib.sha256(stored.read_bytes()).hexdigest() == rec.video_sha256
    assert rec.size_bytes == stored.stat().st_size and rec.media["size_bytes"] == rec.size_bytes
    assert rec.media["video_faces_blurred"] is True and rec.media["original_deleted"] is True
    assert analyses.is_done(rec)  # done for the video it now holds: not analysed again
    assert sorted(p.name for p in stored.parent.iterdir()) == [stored.name]
    copy = frames_of(stored)
    assert len(copy) == 11 and copy[0].shape == (360, 640, 3)
    for rgb in copy:
        assert found(rgb, FACE_HALF) == {"mediapipe": 0, "haar": 0}
    assert "The stored video is a face-blurred copy" in client.get(f"/recordings/{rid}").text


def test_upload_choice_is_parsed() -> None:
    from app.services.recordings import UploadError, parse_meta

    meta = {"hand": "right", "side": "", "block_count": "", "filename": "a.mp4"}
    assert parse_meta(**meta).blur_video is False
    assert parse_meta(**meta, blur_video="0").blur_video is False
    assert parse_meta(**meta, blur_video="1").blur_video is True
    with pytest.raises(UploadError):
        parse_meta(**meta, blur_video="yes please")


def test_upload_form_offers_the_choice(auth: Any, client: Any, factory: Any) -> None:
    auth.login()
    visit = factory("visit")
    html = client.get(f"/visits/{visit.id}").text
    assert 'name="blur_video"' in html and "face-blurred copy only" in html
