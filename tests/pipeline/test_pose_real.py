"""MediaPipe really runs on real pixels: a real photo and the real clips in ../shared/media."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from worker.pipeline import analysis
from worker.pipeline.errors import BackendUnavailableError
from worker.pipeline.kinematics import ANGLE_NAMES
from worker.pipeline.pose.base import BODY_INDEX, available_backends, create_estimator

pytestmark = pytest.mark.slow

# Generous anatomical ranges (degrees) for any real, tracked frame.
RANGES = {name: (0.0, 140.0) for name in ANGLE_NAMES[:14]} | {
    "shoulder": (0.0, 180.0), "elbow": (0.0, 170.0), "wrist": (0.0, 120.0), "trunk": (0.0, 90.0),
}  # fmt: skip


def assert_anatomical(values: np.ndarray) -> None:
    """Every angle is a real number in [0, 180]; the central 96 % lie in anatomical ranges
    (a monocular hand model overshoots on a few frames of a tight fist)."""
    assert np.isfinite(values).all()
    assert (values >= 0).all() and (values <= 180).all()
    for i, name in enumerate(ANGLE_NAMES):
        lo, hi = RANGES[name]
        p2, p98 = np.percentile(values[:, i], [2, 98])
        assert lo <= p2 and p98 <= hi, (name, p2, p98)


def test_registry_lists_mediapipe_and_refuses_unknown() -> None:
    assert "mediapipe" in available_backends()
    with pytest.raises(BackendUnavailableError, match="Unknown pose backend"):
        create_estimator("no-such-model")


def test_messi_photo_gives_body_and_hand(messi_rgb: np.ndarray) -> None:
    est = create_estimator("mediapipe")
    frame = est.estimate(messi_rgb.copy(), "left")
    est.close()
    assert np.isfinite(frame.body_world).all()
    assert (
        frame.body_visibility[[BODY_INDEX["left_shoulder"], BODY_INDEX["left_elbow"]]] > 0.8
    ).all()
    # The tested (left) hand: 21 points, on the image, near the pose's left wrist.
    assert np.isfinite(frame.hand_world).all() and frame.hand_score > 0.3
    w = messi_rgb.shape[1]
    assert (frame.hand_image >= 0).all() and (frame.hand_image[:, 0] <= w).all()
    gap = np.linalg.norm(frame.hand_image[0] - frame.body_image[BODY_INDEX["left_wrist"]])
    assert gap < 60
    # The hand's wrist was moved onto the body's wrist: one frame of reference.
    np.testing.assert_allclose(frame.hand_world[0], frame.body_world[BODY_INDEX["left_wrist"]])
    span = np.linalg.norm(frame.hand_world[12] - frame.hand_world[0])  # wrist to middle tip
    assert 0.08 < span < 0.25  # metres: a real hand


@pytest.fixture(scope="module")
def thumbs_up(media_dir: Path) -> analysis.Analysis:
    return analysis.analyze(media_dir / "upper_body_thumbs_up_720p.mp4", "right")


def test_real_clip_is_tracked_with_anatomical_angles(thumbs_up: analysis.Analysis) -> None:
    a = thumbs_up.angles
    assert thumbs_up.info.width == 1280 and thumbs_up.info.height == 720
    assert abs(len(a.valid) - 7.8 * 22) <= 1
    assert a.valid.mean() > 0.6
    assert_anatomical(a.values[a.valid])
    fingers = a.values[a.valid][:, [ANGLE_NAMES.index(f"{f}_pip") for f in ("middle", "ring")]]
    # A thumbs-up fist: middle and ring fingers clearly bent at the PIP joint.
    assert np.median(fingers) > 45
    assert not a.calibrated
    assert any("Uncalibrated" in w for w in thumbs_up.warnings)
    # Its right elbow lies below the bottom edge: the arm angles are said to be guesses.
    assert any("right elbow or wrist is outside the picture" in w for w in thumbs_up.warnings)


def test_concurrent_models_match_a_plain_sequential_run(
    media_dir: Path, thumbs_up: analysis.Analysis
) -> None:
    # Decode-ahead and Pose/Hands in two threads must not change a single number.
    seq = analysis.AnalysisParams(workers=1, backend_options=(("concurrent", False),))
    one = analysis.analyze(media_dir / "upper_body_thumbs_up_720p.mp4", "right", seq)
    np.testing.assert_array_equal(one.angles.valid, thumbs_up.angles.valid)
    np.testing.assert_allclose(one.angles.values, thumbs_up.angles.values, equal_nan=True)


def test_seated_reach_grasp_clip(media_dir: Path) -> None:
    result = analysis.analyze(media_dir / "seated_reach_grasp_cube_aruco.mp4", "right")
    a = result.angles
    assert a.valid.mean() > 0.8
    assert_anatomical(a.values[a.valid])
    elbow = a.values[a.valid, ANGLE_NAMES.index("elbow")]
    assert elbow.max() - elbow.min() > 10  # the arm really reaches
    assert not any("outside the picture" in w for w in result.warnings)  # the arm in view


def test_wrong_hand_is_noticed(media_dir: Path) -> None:
    # The man reaches with his right hand; claiming "left" must not pass silently.
    try:
        result = analysis.analyze(media_dir / "seated_reach_grasp_cube_aruco.mp4", "left")
    except Exception as exc:  # an error naming the hand is as good as a warning
        assert "left" in str(exc)
    else:
        assert any("right hand moved" in w for w in result.warnings), result.warnings


def test_body_out_of_view_gives_a_clear_message(media_dir: Path) -> None:
    from worker.pipeline.errors import PoseError

    with pytest.raises(PoseError) as exc:
        analysis.analyze(media_dir / "hands_at_table_overshoulder_1080p.mp4", "right")
    assert "never tracked" in exc.value.reason or "No person" in exc.value.reason


def test_second_person_does_not_steal_the_patient(messi_rgb: np.ndarray, tmp_path: Path) -> None:
    """A real person centred (the patient); from frame 30 a second person's arm and hand reach
    in from the right edge, as a therapist's would. Body and hand must stay the patient's."""
    import cv2

    from tests.clips import make_clip

    h, w = 720, 1280
    patient = cv2.resize(messi_rgb, (767, 478))
    other = cv2.resize(messi_rgb, (877, 547))[:, ::-1]
    frames = []
    for i in range(90):
        canvas = np.full((h, w, 3), 90, np.uint8)
        x0 = (w - patient.shape[1]) // 2
        canvas[h - patient.shape[0] :, x0 : x0 + patient.shape[1]] = patient
        if i >= 30:
            canvas[h - other.shape[0] :, w - 380 :] = other[:, :380]
        frames.append(canvas)
    clip = make_clip(tmp_path / "two.mp4", fps=25, size=(w, h), frames=frames,
                     times_s=[i / 25 for i in range(90)])  # fmt: skip
    result = analysis.analyze(clip, "left")
    pose, valid = result.pose, result.angles.valid
    assert valid[22:].mean() > 0.8
    mid_x = 0.5 * (pose.body_image[:, 0, 0] + pose.body_image[:, 1, 0])
    assert np.all(np.abs(mid_x[np.isfinite(mid_x)] - w / 2) < 120)
    gap = np.linalg.norm(pose.hand_image[valid, 0] - pose.body_image[valid, 4], axis=1)
    assert gap.max() < 80  # the tested hand is at the patient's left wrist, every valid frame
