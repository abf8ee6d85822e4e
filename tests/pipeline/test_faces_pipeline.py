"""Every picture an analysis writes has the faces blurred (analyze_file on a real clip).

The clip: the first 3.5 s of ../shared/media/upper_body_thumbs_up_720p.mp4 (a woman facing the
camera), its first half with a grey board over the right half of her face (a half-hidden face,
which the face detectors miss: the pose head box must cover it).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.clips import make_clip
from tests.pipeline.test_faces import FACE, detail, first_frames, found
from worker.pipeline import faces

SOURCE_FPS = 25
HIDDEN_UNTIL = 44  # source frames 0..43 have the board
BOARD_X = 610


@pytest.fixture(scope="module")
def analysed(media_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    from worker.pipeline.analyze_file import analyze_file

    frames = first_frames(media_dir, 88)
    for k in range(HIDDEN_UNTIL):
        frames[k] = frames[k].copy()
        frames[k][FACE[1] : FACE[3], BOARD_X : FACE[2] + 5] = 128
    tmp = tmp_path_factory.mktemp("faces")
    times = [i / SOURCE_FPS for i in range(len(frames))]
    clip = make_clip(tmp / "cut.mp4", fps=SOURCE_FPS, size=(1280, 720), frames=frames,
                     times_s=times)  # fmt: skip
    analyze_file(clip, "right", tmp / "analysis")
    return tmp / "analysis", frames


def undrawn_pixels(img: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels at least 4 px away from the skeleton's colours (render.py)."""
    colours = np.array([(60, 200, 255), (255, 120, 40), (255, 255, 255)], np.int16)
    near = (np.abs(img[:, :, None, :].astype(np.int16) - colours).sum(-1) < 120).any(-1)
    return ~cv2.dilate(near.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)


def written_images(folder: Path) -> list[Path]:
    """Every picture in the analysis folder but the angle plot (overlays, calibration frame,
    the people frame, ...)."""
    pictures = [p for p in folder.rglob("*") if p.suffix in (".png", ".jpg")]
    return sorted(p for p in pictures if p.name != "angles.png")


def test_summary_says_faces_blurred(analysed: tuple[Path, list]) -> None:
    folder, _ = analysed
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["faces_blurred"] is True
    regions = summary["faces"]["regions"]
    assert set(regions) == {str(p.relative_to(folder)) for p in written_images(folder)}
    assert all(n >= 1 for n in regions.values())


def test_no_face_found_on_any_written_image(analysed: tuple[Path, list]) -> None:
    folder, frames = analysed
    assert min(found(frames[60]).values()) >= 1  # the raw frames do show a face
    images = written_images(folder)
    assert len(images) >= 3
    for path in images:
        img = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
        s = img.shape[1] / 1280
        face = faces.scale_box(FACE, s)
        assert found(img, face) == {"mediapipe": 0, "haar": 0}, path.name
        assert faces.detect_mediapipe(img, 0.3) == [], path.name
        # the half of the face in view (the board covers the other half early on) is smooth
        # but for the skeleton drawn over it
        visible = faces.scale_box((FACE[0], FACE[1], BOARD_X, FACE[3]), s)
        raw = cv2.resize(frames[60], (img.shape[1], img.shape[0]), interpolation=cv2.INTER_AREA)
        undrawn = undrawn_pixels(img)
        assert undrawn[round(visible[1]) : round(visible[3]),
                       round(visible[0]) : round(visible[2])].mean() > 0.5  # fmt: skip
        assert detail(img, visible, undrawn) < 0.1 * detail(raw, visible), path.name


def test_blurring_off_is_an_explicit_choice(analysed: tuple[Path, list], tmp_path: Path) -> None:
    """``FaceBlurParams(enabled=False)``: the overlays keep the face (and the summary says so)."""
    from worker.pipeline import render
    from worker.pipeline.artifacts import read_pose

    folder, _ = analysed
    pose = read_pose(folder)
    previews = [(60, cv2.resize(analysed[1][66], (720, 405), interpolation=cv2.INTER_AREA))]
    off = render.write_overlays(tmp_path, previews, pose, np.ones(len(pose), bool), 1,
                                faces.FaceBlurParams(enabled=False))  # fmt: skip
    assert off == [("frame_00060.png", 0)]
    img = cv2.cvtColor(cv2.imread(str(tmp_path / "frame_00060.png")), cv2.COLOR_BGR2RGB)
    assert min(found(img, faces.scale_box(FACE, 720 / 1280)).values()) >= 1
    assert faces.faces_summary(faces.FaceBlurParams(enabled=False), {}) == {
        "faces_blurred": False, "faces": {"regions": {}}}  # fmt: skip
