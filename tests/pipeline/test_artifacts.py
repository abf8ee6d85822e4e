"""The analysis folder: written, read back, and re-calibrated without re-running pose."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tests.skeletons import camera_sequence, random_angles
from worker.pipeline import artifacts
from worker.pipeline.analysis import Analysis
from worker.pipeline.camera import Calibration
from worker.pipeline.kinematics import ANGLE_NAMES, compute_angles
from worker.pipeline.result_warnings import collect_warnings
from worker.pipeline.video import MediaInfo

TRUNK = ANGLE_NAMES.index("trunk")


def write_synthetic(folder: Path, pitch: float) -> Analysis:
    rng = np.random.default_rng(5)
    truth = [dict(random_angles(rng), trunk=0.0) for _ in range(30)]
    pose = camera_sequence(truth, pitch_deg=pitch)
    angles = compute_angles(pose, None)
    info = MediaInfo("mp4", "h264", 1920, 1080, 30.0, 30 / 22, 0, 1)
    result = Analysis(info, pose, angles, Calibration(None), [], collect_warnings(
        pose, angles, Calibration(None)), "synthetic 0")  # fmt: skip
    artifacts.write_analysis(result, folder, extra={"synthetic": True})
    summary = artifacts.read_summary(folder)
    summary["warnings"].append("Synthetic recording (a warning recalibrate does not own)")
    summary.pop("schema")
    artifacts.write_summary(folder / artifacts.SUMMARY_JSON, summary)
    return result


def test_round_trip(tmp_path: Path) -> None:
    result = write_synthetic(tmp_path, pitch=30.0)
    table = artifacts.read_angles(tmp_path)
    np.testing.assert_allclose(table.values, result.angles.values, atol=1e-3)
    np.testing.assert_array_equal(table.valid, result.angles.valid)
    pose = artifacts.read_pose(tmp_path)
    np.testing.assert_allclose(pose.hand_world, result.pose.hand_world)
    assert pose.hand == "right" and pose.image_size == (1920, 1080)
    assert artifacts.read_summary(tmp_path)["synthetic"] is True


def test_an_uncalibrated_summary_states_no_orientation(tmp_path: Path) -> None:
    write_synthetic(tmp_path, pitch=30.0)
    block = artifacts.read_summary(tmp_path)["calibration"]
    assert block["pitch_deg"] is None and block["roll_deg"] is None  # not a measured 0.0° roll
    assert block["applied"] is False
    artifacts.recalibrate(tmp_path, Calibration(30.0, 2.5, "corners", 0.9))
    block = artifacts.read_summary(tmp_path)["calibration"]
    assert block["pitch_deg"] == 30.0 and block["roll_deg"] == 2.5 and block["applied"] is True


def test_recalibrate_fixes_the_trunk_and_only_the_trunk(tmp_path: Path) -> None:
    before = write_synthetic(tmp_path, pitch=30.0).angles
    assert np.allclose(before.values[:, TRUNK], 30.0)  # camera tilt read as a lean
    cal = Calibration(pitch_deg=30.0, roll_deg=0.0, method="corners", confidence=0.9)
    after = artifacts.recalibrate(tmp_path, cal)
    np.testing.assert_allclose(after.values[:, TRUNK], 0.0, atol=1e-6)
    np.testing.assert_allclose(after.values[:, :TRUNK], before.values[:, :TRUNK], atol=1e-9)
    table = artifacts.read_angles(tmp_path)
    np.testing.assert_allclose(table.values[:, TRUNK], 0.0, atol=1e-3)
    summary = artifacts.read_summary(tmp_path)
    assert summary["calibration"]["method"] == "corners"
    assert summary["calibration"]["calibrated"] is True
    assert summary["angles"]["trunk"]["median"] == 0.0
    assert not any("Uncalibrated" in w for w in summary["warnings"])
    assert any(w.startswith("Synthetic recording") for w in summary["warnings"])
    assert summary["synthetic"] is True  # everything else is kept


def test_overlays_spread_over_the_tracked_frames() -> None:
    from worker.pipeline.render import spread_choice

    candidates = list(range(7, 172, 14))  # 12 preview frames over a 172-frame recording
    valid = np.zeros(172, bool)
    valid[49:] = True  # tracking starts late
    assert spread_choice(candidates, valid, 4) == [49, 91, 119, 161]  # not 49, 63, 77, 91
    assert spread_choice(candidates, np.zeros(172, bool), 2) == [7, 161]
    few = np.zeros(172, bool)
    few[[21, 105]] = True
    assert spread_choice(candidates, few, 4) == [7, 21, 105, 161]  # untracked fill the rest
    assert spread_choice([], valid, 4) == [] and spread_choice(candidates, valid, 0) == []


def test_a_slow_frame_rate_is_said() -> None:
    from worker.pipeline.result_warnings import frame_rate_warning
    from worker.pipeline.video import VideoParams

    slow = MediaInfo("mp4", "mpeg4", 260, 238, 10.0, 5.8, 0, 1)
    line = frame_rate_warning(slow, VideoParams())
    assert line is not None and "has 10 frames per second, fewer than the 22" in line
    assert "about 2.2 times" in line
    for fps in (20.0, 25.0, 30.0, 60.0, 0.0):  # at or near the timeline, or unknown: nothing
        assert frame_rate_warning(MediaInfo("mp4", "h264", 1920, 1080, fps, 5.8, 0, 1),
                                  VideoParams()) is None  # fmt: skip


def test_an_arm_beyond_the_picture_is_said() -> None:
    from dataclasses import replace

    from worker.pipeline.pose.base import BODY_INDEX
    from worker.pipeline.result_warnings import arm_outside_warning

    rng = np.random.default_rng(3)
    pose = camera_sequence([random_angles(rng) for _ in range(20)], pitch_deg=20.0)
    image = np.tile(np.array([960.0, 540.0]), (len(pose), 8, 1))  # every joint mid-picture
    angles = compute_angles(pose, 20.0)
    assert angles.valid.all()
    elbow = BODY_INDEX[f"{pose.hand}_elbow"]
    assert arm_outside_warning(replace(pose, body_image=image), angles) is None
    below = image.copy()
    below[:, elbow] = (900.0, 1130.0)  # 50 px under the bottom edge of 1920x1080
    line = arm_outside_warning(replace(pose, body_image=below), angles)
    assert line is not None and line.startswith(f"On 100% of the measured frames the {pose.hand}")
    few = image.copy()
    few[:3, elbow] = (900.0, 1130.0)  # 3 of 20 frames (15 %): reaching out of view, no warning
    assert arm_outside_warning(replace(pose, body_image=few), angles) is None
    # Only valid frames count: the same 3 frames are all of the valid ones -> said.
    some = replace(angles, valid=np.arange(len(pose)) < 3)
    assert arm_outside_warning(replace(pose, body_image=few), some) is not None
