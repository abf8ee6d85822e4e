"""The web routes serve only face-blurred pictures, also from analyses written before faces
were blurred (their summary.json lacks ``faces_blurred``: blurred in place when first served).

The pictures are real frames of ../shared/media/upper_body_thumbs_up_720p.mp4 (a frontal face).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from app.config import get_settings
from app.storage import analysis_dir, stored_path
from tests.pipeline.test_faces import found
from tests.pipeline.test_faces import frame as clip_frame
from worker.pipeline import faces


def _decode(body: bytes) -> np.ndarray:
    bgr = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
    assert bgr is not None
    return np.ascontiguousarray(bgr[..., ::-1])


@pytest.fixture()
def old_analysis(db: Any, factory: Any, media_dir: Path) -> tuple[int, Path, np.ndarray]:
    """A done recording whose analysis folder holds unblurred pictures (written before)."""
    rgb = clip_frame(media_dir, 0)
    rec = factory("recording", status="done", progress=1.0)
    folder = analysis_dir(rec.id)
    (folder / "overlays").mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({"schema": "bbt-analysis/1"}))
    cv2.imwrite(str(folder / "overlays" / "frame_00001.png"), rgb[..., ::-1])
    cv2.imwrite(str(folder / "calibration_frame.jpg"), rgb[..., ::-1])
    rec.artifact_dir = stored_path(folder)
    db.commit()
    return rec.id, folder, rgb


@pytest.mark.parametrize(
    ("url", "name"),
    [("/recordings/{id}/overlays/frame_00001.png", "overlays/frame_00001.png"),
     ("/recordings/{id}/calibration/frame.jpg", "calibration_frame.jpg")],
    ids=["overlay", "calibration-frame"],
)  # fmt: skip
def test_old_pictures_are_blurred_before_serving(
    auth: Any, client: Any, old_analysis: tuple[int, Path, np.ndarray], url: str, name: str
) -> None:
    rid, folder, raw = old_analysis
    assert min(found(raw).values()) >= 1  # the stored picture shows her face
    auth.login()
    r = client.get(url.format(id=rid))
    assert r.status_code == 200
    served = _decode(r.content)
    assert served.shape == raw.shape
    assert found(served) == {"mediapipe": 0, "haar": 0}
    assert faces.detect_mediapipe(served, 0.3) == []
    # blurred for good on disk, once: the next request serves the same bytes
    assert found(cv2.imread(str(folder / name))[..., ::-1].copy()) == {"mediapipe": 0, "haar": 0}
    assert client.get(url.format(id=rid)).content == r.content


def test_pictures_written_blurred_are_served_as_they_are(
    auth: Any, client: Any, old_analysis: tuple[int, Path, np.ndarray]
) -> None:
    rid, folder, _ = old_analysis
    (folder / "summary.json").write_text(json.dumps({"faces_blurred": True}))
    path = folder / "overlays" / "frame_00001.png"
    auth.login()
    r = client.get(f"/recordings/{rid}/overlays/frame_00001.png")
    assert r.status_code == 200 and r.content == path.read_bytes()
    assert not path.with_name(path.name + faces.MARKER_SUFFIX).exists()  # not even looked at


def test_setting_is_on_by_default_and_can_be_turned_off(monkeypatch: pytest.MonkeyPatch) -> None:
    from app.config import Settings

    assert get_settings().face_blur is True
    assert Settings().face_blur_params() == faces.FaceBlurParams()
    monkeypatch.setenv("BBT_FACE_BLUR", "0")
    assert Settings().face_blur is False
    assert Settings().face_blur_params().enabled is False
