"""Trust: only a trusted calibration is applied; clicks, markers and no-box clips are checked.

Known answers: rendered scenes (true pitch, roll and rim corners), a rectangle on the wall above
the table (not the rim), synthetic recordings with a known camera pitch, and the real clips in
../shared/media that show no BBT box (nothing may be trusted there).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from worker.pipeline import artifacts, video
from worker.pipeline.calibration import calibrate_frames
from worker.pipeline.calibration.automatic import box_trust, marker_trust, plausible
from worker.pipeline.calibration.corners import calibrate_corners, is_convex
from worker.pipeline.calibration.scenes import Camera, render_scene
from worker.pipeline.camera import Calibration, applies, focal_from_hfov, withheld
from worker.pipeline.errors import CalibrationError
from worker.pipeline.result_warnings import UNCALIBRATED

TRUNK = -1  # the trunk is the last angle column


def test_people_are_trusted_estimates_are_not_by_default() -> None:
    assert Calibration(20.0, 0.0, "given").trusted
    assert Calibration(20.0, 0.0, "corners", 0.7).trusted
    assert not Calibration(20.0, 0.0, "auto", 0.9).trusted  # a method must say so
    assert not Calibration(None, 0.0, "given").trusted  # nothing to trust
    assert Calibration(20.0, 0.0, "auto", 0.9, trusted=True).trusted


def test_withheld_estimate_keeps_no_box_to_draw() -> None:
    details = {"best_frame": 7, "box_corners_px": [[1, 2]] * 4, "horizon_px": [[0, 5], [9, 6]],
               "reason": "Not applied: x."}  # fmt: skip
    cal = Calibration(31.0, 6.5, "auto", 0.22, details, trusted=False)
    assert not applies(cal)
    out = withheld(cal)
    assert out.pitch_deg is None and out.method == "auto" and out.confidence == 0.22
    assert "box_corners_px" not in out.details and "horizon_px" not in out.details
    assert out.details["estimate"]["pitch_deg"] == 31.0
    assert out.details["estimate"]["box_corners_px"] == [[1, 2]] * 4
    assert out.details["best_frame"] == 7 and out.details["reason"] == "Not applied: x."


def test_plausible_camera_range() -> None:
    assert plausible(30.0, 3.0) == []
    assert "pitch" in plausible(75.0, 0.0)[0] and "roll" in plausible(30.0, 174.0)[0]
    assert plausible(-10.0, 0.0)  # looking up
    # box: consistent, well fitted, plausible -> trusted; each failure says what is wrong
    assert box_trust(0.9, 20, 30, 30.0, 2.0) == []
    assert "2 of 30 frames" in box_trust(0.9, 2, 30, 30.0, 2.0)[0]
    assert "confidence 0.22" in box_trust(0.22, 20, 30, 30.0, 2.0)[0]


def test_spurious_marker_is_not_trusted() -> None:
    """The thumbs-up clip's "marker" near the wrist: 2 of 29 frames, roll 174°, ambiguous."""
    problems = marker_trust(2, 29, 0.0, 0.82, 7.3, 174.0)
    text = "; ".join(problems)
    assert "2 of 29 frames" in text and "roll of 174°" in text
    assert marker_trust(25, 29, 6.0, 0.4, 40.0, 2.0)  # pose jumping between frames
    assert marker_trust(25, 29, 0.5, 0.4, 40.0, 2.0) == []  # a real, steady marker


# ---- clicked corners ------------------------------------------------------------------------


def test_true_rim_clicks_are_accepted_and_trusted() -> None:
    scene = render_scene(5)
    cal = calibrate_frames([(0, scene.frames[0])], "corners", corners=scene.corners_px.ravel())
    assert cal.trusted and applies(cal)
    assert cal.pitch_deg == pytest.approx(scene.camera.pitch_deg, abs=0.1)
    assert 1.9 < cal.details["rim_aspect"] < 2.3
    assert cal.details["reason"].startswith("Applied")


@pytest.mark.parametrize("pitch", [5.0, 15.0])
def test_clicks_on_the_wall_above_the_table_are_refused(pitch: float) -> None:
    """A 50 × 20 cm rectangle on the wall 1 m behind the box, 30-50 cm above the table."""
    cam = Camera(pitch, 0.0, focal_from_hfov(640), (0.0, -0.45, -0.8), (640, 360))
    wall = np.array([[-0.25, -0.3, 1.0], [0.25, -0.3, 1.0], [0.25, -0.5, 1.0],
                     [-0.25, -0.5, 1.0]])  # fmt: skip
    clicks = cam.project(wall)
    assert (clicks >= 0).all() and (clicks[:, 0] < 640).all() and (clicks[:, 1] < 360).all()
    with pytest.raises(CalibrationError) as err:
        calibrate_corners(clicks, cam.size)
    msg = err.value.reason
    assert "do not outline the box's top rim" in msg and "upright surface" in msg
    assert "front-left, front-right, back-right, back-left" in msg  # the order to click in


def test_concave_or_wrong_shaped_clicks_are_refused() -> None:
    scene = render_scene(5)
    c = scene.corners_px
    inside = c.copy()
    inside[2] = c.mean(axis=0)  # one click inside the other three
    with pytest.raises(CalibrationError, match="inside the other three"):
        calibrate_corners(inside, scene.camera.size)
    square = np.array([[200, 300], [300, 300], [300, 200], [200, 200]], float)  # seen head on
    with pytest.raises(CalibrationError, match="Click the rim's four corners in this order"):
        calibrate_corners(square, scene.camera.size)
    assert is_convex(c) and not is_convex(inside[[0, 1, 2, 3]])


# ---- applied or not: summary.json's contract -------------------------------------------------


def _synthetic_folder(folder: Path, pitch: float) -> None:
    from tests.pipeline.test_artifacts import write_synthetic

    write_synthetic(folder, pitch=pitch)


def test_untrusted_estimate_is_never_applied(tmp_path: Path) -> None:
    _synthetic_folder(tmp_path, pitch=30.0)
    before = artifacts.read_angles(tmp_path).values[:, TRUNK]
    wrong = Calibration(-5.0, 6.6, "auto", 0.0, {"reason": "Not applied: no box."}, trusted=False)
    artifacts.recalibrate(tmp_path, wrong)
    block = artifacts.read_summary(tmp_path)["calibration"]
    assert block["trusted"] is False and block["applied"] is False
    assert block["calibrated"] is False and block["pitch_deg"] is None
    assert block["reason"] == "Not applied: no box." and block["estimate"]["pitch_deg"] == -5.0
    np.testing.assert_allclose(artifacts.read_angles(tmp_path).values[:, TRUNK], before, atol=1e-3)
    warnings = artifacts.read_summary(tmp_path)["warnings"]
    assert warnings[0].startswith(UNCALIBRATED) and "No box." in warnings[0]
    assert "printed marker" in warnings[0] and "corners" in warnings[0]
    # a trusted one is applied: the 30° camera tilt leaves the trunk
    right = Calibration(30.0, 0.0, "auto", 0.9, {"reason": "Applied: box."}, trusted=True)
    artifacts.recalibrate(tmp_path, right)
    block = artifacts.read_summary(tmp_path)["calibration"]
    assert block["trusted"] is True and block["applied"] is True and block["pitch_deg"] == 30.0
    np.testing.assert_allclose(artifacts.read_angles(tmp_path).values[:, TRUNK], 0.0, atol=1e-3)


# ---- real clips without a BBT box --------------------------------------------------------------

NO_BOX = ["upper_body_thumbs_up_720p.mp4", "single_hand_reaching_360p.mp4",
          "hands_at_table_overshoulder_1080p.mp4", "desk_box_resting_hands.png"]  # fmt: skip


@pytest.mark.slow
@pytest.mark.media
@pytest.mark.parametrize("name", NO_BOX)
def test_no_bbt_box_nothing_trusted_nothing_applied(media_dir: Path, name: str) -> None:
    from worker.pipeline.analyze_file import calibrate

    cal = calibrate(media_dir / name)
    assert not cal.trusted and not applies(cal)
    assert str(cal.details.get("reason", "")).startswith("Not applied")


@pytest.mark.media
def test_a_marker_seen_once_has_no_spread(media_dir: Path) -> None:
    """The thumbs-up clip's spurious "marker" is found in one frame: its frame-to-frame
    spread is unknown (None), not a perfectly steady 0.0°."""
    from worker.pipeline.calibration import calibrate_video

    clip = media_dir / "upper_body_thumbs_up_720p.mp4"
    cal = calibrate_video(clip, video.probe(clip), "marker")
    assert cal.details["frames_found"] == 1 and cal.details["frame_pitch_spread_deg"] is None
    assert not cal.trusted and "found in only 1 of" in cal.details["reason"]


@pytest.mark.media
def test_real_marker_clip_is_measured_but_not_trusted(media_dir: Path) -> None:
    """The ArUco clip: the pitch is in its known 45-60° range, but the 25 px marker at the
    image's edge gives a roll of about 15° on a level camera and a pose that wobbles between
    frames, so it is not trusted (and not applied)."""
    from worker.pipeline.calibration import calibrate_automatically

    cal = calibrate_automatically(media_dir / "seated_reach_grasp_cube_aruco.mp4")
    assert cal.method == "marker" and 45.0 <= (cal.pitch_deg or 0.0) <= 62.0
    assert not cal.trusted and "roll" in cal.details["reason"]


# ---- other boxes ---------------------------------------------------------------------------


def _scene_with_other_box(seed: int, dims: tuple[float, float, float]) -> tuple[Any, np.ndarray]:
    """A rendered scene whose BBT box is replaced by a plain wood-coloured box of ``dims``
    (length, depth, height; metres) standing where it stood (synthetic)."""
    import cv2

    from worker.pipeline.calibration.scenes import SceneParams

    sc = render_scene(seed, SceneParams(occluders=False, camera_effects=False))
    img = sc.frames[0].copy()
    img[sc.mask > 0] = np.median(img[sc.mask == 0][-2000:], axis=0)  # the BBT box is gone
    length, depth, height = dims
    x, z = (-length / 2, length / 2), (-depth / 2, depth / 2)

    def rect(y: float) -> np.ndarray:
        return np.array([[x[0], y, z[0]], [x[1], y, z[0]], [x[1], y, z[1]], [x[0], y, z[1]]])

    top, bottom = sc.camera.project(rect(-height)), sc.camera.project(rect(0.0))
    colour = np.array((196, 150, 100), float)  # the BBT box's own wood colour
    hull = cv2.convexHull(np.vstack([top, bottom]).astype(np.float32)).astype(np.int32)
    front = np.array([bottom[0], bottom[1], top[1], top[0]]).astype(np.int32)
    for poly, shade in ((hull, 0.8), (top.astype(np.int32), 1.0), (front, 0.9)):
        cv2.fillConvexPoly(img, poly, tuple(int(v) for v in colour * shade))
    return sc, img


@pytest.mark.parametrize(
    ("dims", "trusted"),
    [((0.33, 0.20, 0.12), False), ((0.19, 0.07, 0.29), False), ((0.537, 0.254, 0.085), True)],
    ids=["shoe-box", "cereal-box", "closed-box-of-bbt-size"],
)
def test_other_boxes_are_not_taken_for_the_bbt_box(
    dims: tuple[float, float, float], trusted: bool
) -> None:
    """A shoe box and a cereal box in the BBT box's colour are not trusted; a box of the BBT
    box's own size is (it is that geometry), with the right pitch."""
    scene, img = _scene_with_other_box(3, dims)
    cal = calibrate_frames([(k, img) for k in range(6)])
    assert cal.trusted is trusted
    if trusted:
        assert cal.pitch_deg == pytest.approx(scene.camera.pitch_deg, abs=2.0)


def test_a_borderline_box_is_trusted_when_single_frames_agree() -> None:
    """Rendered scene (synthetic, ``scenes.WIDE`` tuning seed 200, true pitch 38.8°): its box
    confidence is borderline (``needs_spread``), and fits to single frames agree within 1°, so
    the job measures the spread itself and trusts it; a confident scene (seed 202) skips it."""
    from worker.pipeline.calibration.automatic import BOX_MAX_SPREAD_DEG, needs_spread
    from worker.pipeline.calibration.scenes import WIDE

    scene = render_scene(200, WIDE, n_frames=6)
    cal = calibrate_frames(list(enumerate(scene.frames)), "auto")
    assert needs_spread(cal.confidence) and cal.trusted
    assert cal.pitch_deg is not None and abs(cal.pitch_deg - scene.camera.pitch_deg) < 2.0
    spread = cal.details["frame_pitch_spread_deg"]
    assert spread <= BOX_MAX_SPREAD_DEG and len(cal.details["frame_pitches_deg"]) >= 2
    assert f"agree within {spread:.1f}°" in cal.details["reason"]
    sure = render_scene(202, WIDE, n_frames=6)
    confident = calibrate_frames(list(enumerate(sure.frames)), "auto")
    assert confident.trusted and not needs_spread(confident.confidence)
    assert "frame_pitch_spread_deg" not in confident.details
