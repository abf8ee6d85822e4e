"""Kinematics: known angles in, the same angles out."""

from __future__ import annotations

import numpy as np
import pytest

from tests.skeletons import camera_sequence, random_angles
from worker.pipeline.camera import camera_to_world
from worker.pipeline.filtering import UNFILTERED
from worker.pipeline.kinematics import (
    ANGLE_NAMES,
    N_ANGLES,
    KinematicsParams,
    align_to_gravity,
    angle_between,
    compute_angles,
    finger_angles,
)

# Random, unrelated angles on every frame: no real motion, so these geometry checks run with
# the temporal filter off (tests/pipeline/test_filtering.py covers filtering).
RAW = KinematicsParams(filtering=UNFILTERED)


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("pitch", [0.0, 20.0, 45.0])
def test_chosen_angles_come_back_within_half_a_degree(side: str, pitch: float) -> None:
    rng = np.random.default_rng(7)
    truth = [random_angles(rng) for _ in range(40)]
    seq = camera_sequence(truth, pitch_deg=pitch, roll_deg=4.0, side=side)
    got = compute_angles(seq, pitch_deg=pitch, roll_deg=4.0, params=RAW)
    want = np.array([[a[n] for n in ANGLE_NAMES] for a in truth])
    assert got.values.shape == (40, N_ANGLES)
    assert got.valid.all()
    np.testing.assert_allclose(got.values, want, atol=0.5)


def test_straight_finger_reads_zero() -> None:
    hand = np.zeros((1, 21, 3))
    for base in (1, 5, 9, 13, 17):
        for k in range(4):
            hand[0, base + k] = [0.02 * base, -0.03 * (k + 1), 0.01 * (k + 1)]
    hand[0, 0] = [0.0, 0.0, 0.0]
    # Each finger's MCP..TIP lies on one line through the wrist: every angle 0.
    for base in (5, 9, 13, 17):
        direction = np.array([0.02 * base, -0.03, 0.01])
        hand[0, base : base + 4] = [direction * (k + 1) for k in range(4)]
    hand[0, 1:5] = [np.array([0.05, -0.01, 0.0]) * (k + 1) for k in range(4)]
    np.testing.assert_allclose(finger_angles(hand), 0.0, atol=1e-6)


def test_pitch_alignment_makes_an_upright_trunk_read_zero() -> None:
    rng = np.random.default_rng(1)
    frames = [dict(random_angles(rng), trunk=0.0) for _ in range(5)]
    seq = camera_sequence(frames, pitch_deg=35.0)
    aligned = compute_angles(seq, pitch_deg=35.0)
    np.testing.assert_allclose(aligned.values[:, ANGLE_NAMES.index("trunk")], 0.0, atol=1e-6)
    # Without the calibration the camera tilt shows up as a fake 35° lean, flagged uncalibrated.
    raw = compute_angles(seq, pitch_deg=None)
    assert not raw.calibrated
    np.testing.assert_allclose(raw.values[:, ANGLE_NAMES.index("trunk")], 35.0, atol=1e-6)


def test_only_the_trunk_depends_on_the_calibration() -> None:
    rng = np.random.default_rng(2)
    seq = camera_sequence([random_angles(rng) for _ in range(5)], pitch_deg=30.0)
    a, b = compute_angles(seq, 30.0), compute_angles(seq, 0.0)
    np.testing.assert_allclose(a.values[:, :17], b.values[:, :17], atol=1e-9)
    assert np.abs(a.values[:, 17] - b.values[:, 17]).max() > 5


def test_camera_convention_looking_down_sends_the_optical_axis_down() -> None:
    # y is down in the world frame: a camera pitched down 30° looks along +y partly.
    np.testing.assert_allclose(camera_to_world(30.0) @ [0, 0, 1], [0, 0.5, np.sqrt(3) / 2])
    # The image's "down" axis tilts back towards the camera.
    np.testing.assert_allclose(camera_to_world(30.0) @ [0, 1, 0], [0, np.sqrt(3) / 2, -0.5])
    # Positive roll turns the camera's x axis towards world "down".
    assert (camera_to_world(0.0, 10.0) @ [1, 0, 0])[1] > 0
    R = camera_to_world(25.0, -7.0)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(align_to_gravity(np.eye(3), 25.0, -7.0), R.T, atol=1e-12)


def test_untracked_frames_are_marked_not_invented() -> None:
    rng = np.random.default_rng(3)
    seq = camera_sequence([random_angles(rng) for _ in range(6)], pitch_deg=10.0)
    seq.hand_world[2] = np.nan
    seq.hand_score[2] = 0.0
    seq.body_visibility[4, :] = 0.1
    got = compute_angles(seq, 10.0)
    assert got.valid.tolist() == [True, True, False, True, False, True]
    assert np.isnan(got.values[2, :14]).all()


def test_angle_between_is_nan_for_degenerate_vectors() -> None:
    out = angle_between(np.array([[0.0, 0, 0], [1, 0, 0]]), np.array([[1.0, 0, 0], [-1, 0, 0]]))
    assert np.isnan(out[0])
    assert out[1] == pytest.approx(180.0)


def test_bad_shapes_are_refused() -> None:
    with pytest.raises(ValueError, match=r"\(T, 21, 3\)"):
        finger_angles(np.zeros((3, 20, 3)))
