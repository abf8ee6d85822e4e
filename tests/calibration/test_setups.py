"""Saved camera setups: save, load, reuse, and refuse a different camera placement."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.cli import main
from worker.pipeline.calibration import calibrate_frames
from worker.pipeline.calibration.scenes import render_scene
from worker.pipeline.calibration.setups import (
    load_setup,
    save_setup,
    setup_from_calibration,
    setup_to_calibration,
)
from worker.pipeline.camera import Calibration
from worker.pipeline.errors import CalibrationError


def test_round_trip(tmp_path: Path) -> None:
    cal = Calibration(21.5, -3.0, "corners", 1.0, {"image_size": [640, 360], "focal_px": 500.0})
    setup = setup_from_calibration("Room 2 tripod", cal, "visit1.mp4")
    path = save_setup(setup, tmp_path / "room2.json")
    again = load_setup(path)
    assert again == setup
    reused = setup_to_calibration(again, (1280, 720))  # same aspect, other resolution
    assert (reused.pitch_deg, reused.roll_deg, reused.method) == (21.5, -3.0, "setup")
    assert reused.details["setup"] == "Room 2 tripod"
    with pytest.raises(CalibrationError, match="not the same camera placement"):
        setup_to_calibration(again, (360, 640))  # portrait


def test_refusals(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match="uncalibrated"):
        setup_from_calibration("x", Calibration(pitch_deg=None))
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(CalibrationError, match="could not be read"):
        load_setup(bad)
    with pytest.raises(CalibrationError, match="setup"):
        calibrate_frames([(0, np.zeros((4, 4, 3), np.uint8))], "setup")


def test_cli_save_then_reuse(tmp_path: Path, capsys) -> None:
    scene = render_scene(31)
    png = tmp_path / "frame.png"
    cv2.imwrite(str(png), cv2.cvtColor(scene.frames[0], cv2.COLOR_RGB2BGR))
    corners = ",".join(f"{v:.2f}" for v in scene.corners_px.ravel())
    setup = tmp_path / "tripod.json"
    args = ["calibrate", str(png), "--method", "corners", "--corners", corners,
            "--save-setup", str(setup), "--name", "tripod"]  # fmt: skip
    assert main(args) == 0
    first = json.loads(capsys.readouterr().out)
    assert json.loads(setup.read_text())["name"] == "tripod"
    assert main(["calibrate", str(png), "--method", "setup", "--setup", str(setup)]) == 0
    reused = json.loads(capsys.readouterr().out)
    assert reused["method"] == "setup"
    assert reused["pitch_deg"] == pytest.approx(first["pitch_deg"], abs=1e-3)
