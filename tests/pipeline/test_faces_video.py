"""The face-blurred copy of a video follows a face between detections (worker.pipeline.video_blur).

The clip: 1 s of ../shared/media/upper_body_thumbs_up_720p.mp4 at half size; from frame 8 on, a
grey board hides most of her face, so the face detectors find nothing on the frames they run on
from then (10, 15, 20): only the region held from frame 5 keeps the part in view blurred.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.clips import make_clip
from tests.pipeline.test_faces import FACE, detail, first_frames, found
from worker.pipeline import decode, faces, video, video_blur

HALF = 0.5
FACE_HALF = faces.scale_box(FACE, HALF)
BOARD_X = 280  # the board hides her face right of this (560 px at full size): ~60 % of it
VISIBLE = (FACE_HALF[0], FACE_HALF[1], BOARD_X, FACE_HALF[3])


@pytest.fixture(scope="module")
def turning_clip(media_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    frames = [cv2.resize(f, (640, 360), interpolation=cv2.INTER_AREA)
              for f in first_frames(media_dir, 25)]  # fmt: skip
    y0, y1, x1 = round(FACE_HALF[1]), round(FACE_HALF[3]), round(FACE_HALF[2]) + 3
    for k in range(8, 25):
        frames[k] = frames[k].copy()
        frames[k][y0:y1, BOARD_X:x1] = 128
    path = tmp_path_factory.mktemp("video") / "turning.mp4"
    make_clip(path, fps=25, size=(640, 360), frames=frames, times_s=[i / 25 for i in range(25)])
    return path, frames


def decoded(path: Path) -> list[np.ndarray]:
    info = video.probe(path, video.VideoParams(min_duration_s=0.0))
    return [f.rgb for f in decode.iter_frames(path, info, video.VideoParams(fps=info.fps))]


def test_face_stays_blurred_between_detections(
    turning_clip: tuple[Path, list], tmp_path: Path
) -> None:
    src, raw = turning_clip
    assert all(faces.detect_faces(raw[k]) == [] for k in (10, 15, 20))  # hidden: missed
    assert found(raw[5], FACE_HALF)["mediapipe"] == 1
    report = video_blur.blur_video(src, tmp_path / "held.mp4")
    out = decoded(tmp_path / "held.mp4")
    assert report.frames == len(out) == 25 and report.frames_blurred == 25
    for k, rgb in enumerate(out):
        assert detail(rgb, VISIBLE) < 0.1 * detail(raw[k], VISIBLE), k
        assert found(rgb, FACE_HALF) == {"mediapipe": 0, "haar": 0}, k
    # without holding regions between detections the half face in view stays sharp
    video_blur.blur_video(src, tmp_path / "unheld.mp4", params=video_blur.VideoBlurParams(
        hold_s=0.0, detect_every=5))  # fmt: skip
    unheld = decoded(tmp_path / "unheld.mp4")
    assert detail(unheld[15], VISIBLE) > 0.5 * detail(raw[15], VISIBLE)


def test_head_track_blurs_without_any_detection(
    turning_clip: tuple[Path, list], tmp_path: Path
) -> None:
    """The patient's head from the keypoints alone (detectors off) covers the face."""
    src, raw = turning_clip
    shoulders = np.array([(887.0, 661.0), (362.0, 645.0), *[(np.nan, np.nan)] * 6]) * HALF
    times = np.arange(22) / 22
    heads = video_blur.HeadTrack.from_keypoints(times, np.repeat(shoulders[None], 22, axis=0))
    none = video_blur.VideoBlurParams(faces=faces.FaceBlurParams(mp_min_confidence=1.1, haar=False))
    video_blur.blur_video(src, tmp_path / "heads.mp4", heads, none)
    for k, rgb in enumerate(decoded(tmp_path / "heads.mp4")):
        assert detail(rgb, VISIBLE) < 0.1 * detail(raw[k], VISIBLE), k
