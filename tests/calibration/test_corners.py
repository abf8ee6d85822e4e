"""Manual calibration from the four top-rim corners."""

from __future__ import annotations

import numpy as np
import pytest

from worker.pipeline.calibration import calibrate_frames
from worker.pipeline.calibration.corners import calibrate_corners, order_corners
from worker.pipeline.calibration.scenes import render_scene
from worker.pipeline.errors import CalibrationError


@pytest.mark.parametrize("seed", [0, 5, 9, 21])
def test_round_trip_with_and_without_focal(seed: int) -> None:
    scene = render_scene(seed)
    cam = scene.camera
    shuffled = scene.corners_px[[2, 0, 3, 1]]
    for focal in (None, cam.focal_px):
        res = calibrate_corners(shuffled, cam.size, focal_px=focal)
        assert res.pitch_deg == pytest.approx(cam.pitch_deg, abs=0.05)
        assert res.roll_deg == pytest.approx(cam.roll_deg, abs=0.05)
    assert np.allclose(order_corners(shuffled), scene.corners_px)


def test_clicked_corners_with_pixel_noise() -> None:
    scene = render_scene(4)
    noisy = scene.corners_px + np.random.default_rng(0).normal(0, 1.0, (4, 2))
    res = calibrate_corners(noisy, scene.camera.size)
    assert res.pitch_deg == pytest.approx(scene.camera.pitch_deg, abs=3.0)


def test_method_gives_overlay() -> None:
    scene = render_scene(2)
    cal = calibrate_frames([(7, scene.frames[0])], "corners", corners=scene.corners_px.ravel())
    assert cal.method == "corners" and cal.confidence > 0.5
    assert cal.details["best_frame"] == 7
    assert len(cal.details["box_corners_px"]) == 4 and len(cal.details["horizon_px"]) == 2


def test_bad_corners() -> None:
    with pytest.raises(CalibrationError):
        calibrate_corners(np.zeros((3, 2)), (640, 360))
    with pytest.raises(CalibrationError):
        calibrate_corners(np.ones((4, 2)), (640, 360))
    with pytest.raises(CalibrationError, match="four box corners"):
        calibrate_frames([(0, np.zeros((10, 10, 3), np.uint8))], "corners")
