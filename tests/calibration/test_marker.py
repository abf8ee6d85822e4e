"""Marker calibration: a synthetic marker on a rendered table, and the real ArUco clip."""

from __future__ import annotations

import logging

import cv2
import numpy as np
import pytest

from worker.pipeline import video
from worker.pipeline.calibration import calibrate_frames, calibrate_video
from worker.pipeline.calibration.marker import MarkerParams, marker_calibration
from worker.pipeline.calibration.scenes import SceneParams, render_scene
from worker.pipeline.errors import CalibrationError

log = logging.getLogger(__name__)


def marker_scene(seed: int) -> tuple[np.ndarray, float, float, float]:
    """An 8 cm DICT_4X4_50 marker (with its white border) lying on the table before the box."""
    scene = render_scene(seed, SceneParams(occluders=False))
    cam = scene.camera
    img = cv2.aruco.generateImageMarker(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50),
                                        7, 200)  # fmt: skip
    img = cv2.copyMakeBorder(img, 25, 25, 25, 25, cv2.BORDER_CONSTANT, value=(255,))
    s, z = 0.04, -0.18  # half-size and position (metres)
    # Marker image corners (TL, TR, BR, BL) -> far-left, far-right, near-right, near-left.
    world = np.array([[-s, 0, z + s], [s, 0, z + s], [s, 0, z - s], [-s, 0, z - s]])
    dst = cam.project(world).astype(np.float32)
    src = np.array([[0, 0], [249, 0], [249, 249], [0, 249]], np.float32)
    H = cv2.getPerspectiveTransform(src, dst)
    w, h = cam.size
    warped = cv2.warpPerspective(img, H, (w, h), flags=cv2.INTER_LINEAR, borderValue=(0,))
    cover = cv2.warpPerspective(np.full_like(img, 255), H, (w, h), borderValue=(0,))
    rgb = scene.frames[0].copy()
    rgb[cover > 128] = np.repeat(warped[cover > 128, None], 3, axis=1)
    return rgb, cam.pitch_deg, cam.roll_deg, cam.focal_px


@pytest.mark.parametrize("seed", [1, 8, 13])
def test_synthetic_marker_on_table(seed: int) -> None:
    rgb, pitch, roll, focal = marker_scene(seed)
    res = marker_calibration([(0, rgb)], MarkerParams(dictionary="DICT_4X4_50", focal_px=focal))
    assert res.marker_id == 7
    assert res.pitch_deg == pytest.approx(pitch, abs=2.5)
    assert res.roll_deg == pytest.approx(roll, abs=2.5)


def test_no_marker_raises() -> None:
    with pytest.raises(CalibrationError, match="marker"):
        calibrate_frames([(0, np.full((100, 100, 3), 128, np.uint8))], "marker")
    with pytest.raises(CalibrationError, match="dictionary"):
        marker_calibration([(0, np.zeros((10, 10, 3), np.uint8))], MarkerParams(dictionary="X"))


@pytest.mark.media
def test_real_aruco_clip_recovers_the_table_plane(media_dir) -> None:
    path = media_dir / "seated_reach_grasp_cube_aruco.mp4"
    if not path.is_file():
        pytest.skip("seated_reach_grasp_cube_aruco.mp4 not in the media folder")
    info = video.probe(path, video.VideoParams(min_duration_s=0.0))
    cal = calibrate_video(path, info, method="marker")
    log.warning("real ArUco clip: pitch %.2f roll %.2f, marker in %s/%s frames", cal.pitch_deg,
                cal.roll_deg, cal.details["frames_found"], cal.details["frames_used"])  # fmt: skip
    assert cal.method == "marker"
    assert cal.details["frames_found"] >= 0.3 * cal.details["frames_used"]
    # The README: a camera tilted steeply down, about 45-60°.
    assert cal.pitch_deg is not None and 40.0 <= cal.pitch_deg <= 65.0


def test_synthetic_marker_on_box_front() -> None:
    """A 7 cm marker stuck upright on the front face (720p): its "up" edge gives pitch, roll."""
    from worker.pipeline.calibration.box import BOX_HEIGHT_M, BOX_WIDTH_M, box_axes

    scene = render_scene(17, SceneParams(size=(1280, 720), occluders=False))
    cam = scene.camera
    img = cv2.aruco.generateImageMarker(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50),
                                        3, 200)  # fmt: skip
    img = cv2.copyMakeBorder(img, 25, 25, 25, 25, cv2.BORDER_CONSTANT, value=(255,))
    ex, ez, up = box_axes(scene.yaw_deg)
    mid = -BOX_WIDTH_M / 2 * ez + BOX_HEIGHT_M / 2 * up
    s = 0.035
    world = np.array([mid - s * ex + s * up, mid + s * ex + s * up, mid + s * ex - s * up,
                      mid - s * ex - s * up])  # TL, TR, BR, BL  # fmt: skip
    dst = cam.project(world).astype(np.float32)
    src = np.array([[0, 0], [249, 0], [249, 249], [0, 249]], np.float32)
    H = cv2.getPerspectiveTransform(src, dst)
    w, h = cam.size
    warped = cv2.warpPerspective(img, H, (w, h), borderValue=(0,))
    cover = cv2.warpPerspective(np.full_like(img, 255), H, (w, h), borderValue=(0,))
    rgb = scene.frames[0].copy()
    rgb[cover > 128] = np.repeat(warped[cover > 128, None], 3, axis=1)
    params = MarkerParams(dictionary="DICT_4X4_50", placement="front", focal_px=cam.focal_px)
    res = marker_calibration([(0, rgb)], params)
    assert res.pitch_deg == pytest.approx(cam.pitch_deg, abs=3.0)
    assert res.roll_deg == pytest.approx(cam.roll_deg, abs=3.0)
