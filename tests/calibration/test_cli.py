"""``bbt calibrate`` JSON output and one-line errors; calibrate_video on a real mp4 file."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.cli import main
from worker.pipeline.calibration import SamplingParams, calibrate_video, sample_indices
from worker.pipeline.calibration.scenes import SceneParams, render_scene

PARAMS = SceneParams(size=(480, 270))


@pytest.fixture(scope="module")
def scene_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    d = tmp_path_factory.mktemp("calib")
    scene = render_scene(23, PARAMS, n_frames=8)
    png = d / "scene.png"
    cv2.imwrite(str(png), cv2.cvtColor(scene.frames[0], cv2.COLOR_RGB2BGR))
    mp4 = d / "scene.mp4"
    w, h = PARAMS.size
    out = cv2.VideoWriter(str(mp4), cv2.VideoWriter.fourcc(*"mp4v"), 2.0, (w, h))
    for f in scene.frames:
        out.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    out.release()
    return {"png": png, "mp4": mp4, "scene": scene}


def test_cli_auto_prints_json(scene_files, capsys) -> None:
    assert main(["calibrate", str(scene_files["png"])]) == 0
    out = json.loads(capsys.readouterr().out)
    scene = scene_files["scene"]
    assert set(out) >= {"pitch_deg", "roll_deg", "confidence", "trusted", "method", "best_frame"}
    assert out["method"] == "auto" and out["best_frame"] == 0
    assert out["pitch_deg"] == pytest.approx(scene.camera.pitch_deg, abs=4.0)
    assert len(out["details"]["box_corners_px"]) == 4
    # one photo cannot show the box consistently across frames: measured, never trusted
    assert out["trusted"] is False and "1 of 1 frames" in out["reason"]


def test_cli_corners(scene_files, capsys) -> None:
    scene = scene_files["scene"]
    text = ",".join(f"{v:.2f}" for v in scene.corners_px.ravel())
    assert (
        main(["calibrate", str(scene_files["png"]), "--method", "corners", "--corners", text]) == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out["method"] == "corners"
    assert out["pitch_deg"] == pytest.approx(scene.camera.pitch_deg, abs=0.2)
    assert out["roll_deg"] == pytest.approx(scene.camera.roll_deg, abs=0.2)


def test_cli_errors_are_one_line(tmp_path: Path, capsys) -> None:
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((200, 300, 3), 90, np.uint8))
    assert main(["calibrate", str(blank)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err
    assert main(["calibrate", str(tmp_path / "missing.mp4")]) == 2
    assert main(["calibrate", str(blank), "--method", "corners"]) == 2
    assert "four box corners" in capsys.readouterr().err
    not_video = tmp_path / "x.mp4"
    not_video.write_text("hello")
    assert main(["calibrate", str(not_video)]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_calibrate_video_on_sampled_frames(scene_files) -> None:
    cal = calibrate_video(scene_files["mp4"])
    scene = scene_files["scene"]
    assert cal.method == "auto" and cal.pitch_deg is not None
    assert cal.pitch_deg == pytest.approx(scene.camera.pitch_deg, abs=2.0)
    assert cal.details["frames_used"] >= 4
    json.dumps(cal.details)  # serialisable for the web page


def test_sampling_is_bounded() -> None:
    idx = sample_indices(60.0, SamplingParams())
    assert len(idx) == 30 and idx == sorted(idx) and idx[-1] < 60 * 22
    assert len(sample_indices(2.0, SamplingParams())) == 10


def test_analysis_falls_back_to_uncalibrated_with_the_reason(scene_files, tmp_path: Path) -> None:
    """The calibration stage of ``bbt analyze`` and the worker (one function for both)."""
    from worker.pipeline.analyze_file import calibrate

    ok = calibrate(scene_files["mp4"])
    assert ok.method == "auto" and ok.pitch_deg is not None
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((200, 300, 3), 90, np.uint8))
    cal = calibrate(blank)
    assert cal.pitch_deg is None and cal.method == "uncalibrated"
    assert "box" in cal.details["auto_error"].lower()  # the box method's reason is kept


def test_corners_on_a_chosen_video_frame(scene_files, capsys) -> None:
    scene = scene_files["scene"]
    text = ",".join(f"{v:.2f}" for v in scene.corners_px.ravel())
    args = ["calibrate", str(scene_files["mp4"]), "--method", "corners", "--corners", text,
            "--frame", "30"]  # fmt: skip
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["best_frame"] == 30
    assert out["pitch_deg"] == pytest.approx(scene.camera.pitch_deg, abs=0.2)
    assert main([*args[:-1], "100000"]) == 2
    assert "no frame" in capsys.readouterr().err


def test_automatic_calibration_falls_back_to_the_marker(media_dir: Path) -> None:
    """The real ArUco clip has no BBT box: the box method fails, the marker method answers."""
    from worker.pipeline.calibration import calibrate_automatically

    cal = calibrate_automatically(media_dir / "seated_reach_grasp_cube_aruco.mp4")
    assert cal.method == "marker"
    assert 45.0 <= cal.pitch_deg <= 62.0  # camera tilted steeply down at the table
