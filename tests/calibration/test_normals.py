"""Normals -> pitch: analytic planes, the camera-frame convention and its sign."""

from __future__ import annotations

import numpy as np
import pytest

from worker.pipeline.calibration.normals import (
    estimate_pitch,
    pitch_angles,
    pitch_roll_from_up,
    surface_normals,
    up_vector,
)
from worker.pipeline.camera import camera_to_world
from worker.pipeline.errors import CalibrationError


def plane_point_map(normal: np.ndarray, h: int = 30, w: int = 40, f: float = 50.0) -> np.ndarray:
    """Ray-cast the plane n·X = 1 (camera frame) through a pinhole camera -> (h, w, 3)."""
    u, v = np.meshgrid(np.arange(w) - w / 2, np.arange(h) - h / 2)
    rays = np.stack([u / f, v / f, np.ones_like(u, float)], axis=-1)
    t = 1.0 / (rays @ normal)
    return rays * t[..., None]


def front_face_normal(pitch: float, roll: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """Camera-frame inward normal of a vertical face turned by yaw, camera pitch/roll."""
    y = np.radians(yaw)
    world = np.array([np.sin(y), 0.0, np.cos(y)])
    return camera_to_world(pitch, roll).T @ world


def test_plane_facing_camera() -> None:
    n = surface_normals(plane_point_map(np.array([0.0, 0.0, 1.0])))
    assert np.allclose(n[:-1, :-1], [0, 0, 1])
    assert np.isnan(n[-1]).all() and np.isnan(n[:, -1]).all()


def test_convention_inward_normal_is_0_minus_sin_cos() -> None:
    # DESIGN §3.2: pitched down by p, the front face's inward normal is (0, −sin p, cos p).
    p = np.radians(30.0)
    assert np.allclose(front_face_normal(30.0), [0, -np.sin(p), np.cos(p)])
    assert pitch_angles(front_face_normal(30.0)) == pytest.approx(60.0)  # θ = 90° − p


@pytest.mark.parametrize("theta", [90.0, 80.0, 60.0, 45.0, 100.0])
def test_plane_tilted_by_theta_gives_theta(theta: float) -> None:
    t = np.radians(theta)
    normal = np.array([0.0, -np.cos(t), np.sin(t)])  # atan2(n_z, −n_y) = θ
    points = plane_point_map(normal)
    front = np.ones(points.shape[:2], bool)
    assert np.nanmedian(pitch_angles(surface_normals(points))) == pytest.approx(theta, abs=1e-6)
    assert estimate_pitch(points, front) == pytest.approx(90.0 - theta, abs=1e-6)


@pytest.mark.parametrize("pitch", [0.0, 15.0, 45.0])
def test_sign_looking_down_is_positive(pitch: float) -> None:
    points = plane_point_map(front_face_normal(pitch) / 0.5)
    assert estimate_pitch(points, np.ones(points.shape[:2], bool)) == pytest.approx(pitch, abs=1e-6)


def test_roll_removed_before_the_papers_formula() -> None:
    points = plane_point_map(front_face_normal(30.0, roll=8.0, yaw=12.0) / 0.5)
    front = np.ones(points.shape[:2], bool)
    assert estimate_pitch(points, front, roll_deg=8.0) == pytest.approx(30.0, abs=1e-6)
    assert abs(estimate_pitch(points, front) - 30.0) > 0.1  # the paper's formula ignores roll


@pytest.mark.parametrize(("pitch", "roll"), [(0.0, 0.0), (30.0, -7.0), (45.0, 10.0)])
def test_up_vector_round_trip(pitch: float, roll: float) -> None:
    up = up_vector(pitch, roll)
    assert np.allclose(camera_to_world(pitch, roll) @ up, [0, -1, 0])
    assert pitch_roll_from_up(up) == pytest.approx((pitch, roll))


def test_bad_input() -> None:
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        surface_normals(np.zeros((4, 4)))
    with pytest.raises(CalibrationError):
        estimate_pitch(np.zeros((4, 4, 3)), np.zeros((4, 4), bool))
