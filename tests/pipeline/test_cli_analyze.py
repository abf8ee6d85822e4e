"""`bbt analyze`: the files it writes, and one plain line (no traceback) on bad input."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.clips import make_clip
from worker.pipeline.artifacts import CSV_COLUMNS, read_angles
from worker.pipeline.kinematics import ANGLE_NAMES


def bbt(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=300
    )


def assert_one_line_error(proc: subprocess.CompletedProcess[str], needle: str) -> None:
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, proc.stderr
    assert needle in errors[0]


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda d: d.joinpath("notes.mp4").write_text("not a video") and d / "notes.mp4",
         "not a video"),
        (lambda d: d.joinpath("empty.mov").write_bytes(b"") or d / "empty.mov", "empty"),
        (lambda d: make_clip(d / "short.mp4", duration_s=1.5), "at least 3 s"),
        (lambda d: make_clip(d / "tiny.mp4", size=(96, 64)), "96×64"),
        (lambda d: d / "missing.mp4", "does not exist"),
    ],
    ids=["not-a-video", "empty", "too-short", "resolution", "missing"],
)  # fmt: skip
def test_bad_input_is_one_line(tmp_path: Path, make, needle: str) -> None:  # type: ignore[no-untyped-def]
    proc = bbt("analyze", str(make(tmp_path)), "--hand", "left", "--out", str(tmp_path / "o"))
    assert_one_line_error(proc, needle)
    assert not (tmp_path / "o").exists()  # nothing half-written


def test_nobody_in_view(tmp_path: Path) -> None:
    clip = make_clip(tmp_path / "empty_room.mp4", duration_s=3.5, size=(640, 360))
    proc = bbt("analyze", str(clip), "--hand", "right", "--out", str(tmp_path / "o"))
    assert_one_line_error(proc, "No person")


def test_too_long_limit_comes_from_settings(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    clip = make_clip(tmp_path / "long.mp4", duration_s=6.0)
    monkeypatch.setenv("BBT_MAX_VIDEO_SECONDS", "5")
    proc = bbt("analyze", str(clip), "--hand", "right")
    assert_one_line_error(proc, "limit")


@pytest.mark.slow
def test_analyze_writes_the_documented_folder(media_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = bbt("analyze", str(media_dir / "seated_reach_grasp_cube_aruco.mp4"), "--hand",
               "right", "--pitch", "40", "--out", str(out))  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    with (out / "angles.csv").open() as fh:
        header = next(csv.reader(fh))
    assert tuple(header) == CSV_COLUMNS
    assert [h.removesuffix("_deg") for h in header[2:]] == list(ANGLE_NAMES)
    table = read_angles(out)
    assert table.values.shape[1] == 18 and table.valid.mean() > 0.8
    np.testing.assert_allclose(np.diff(table.times_s), 1 / 22, atol=1e-3)
    kp = np.load(out / "keypoints.npz")
    assert kp["hand_world"].shape == (len(table.times_s), 21, 3)
    assert kp["body_image"].shape == (len(table.times_s), 8, 2)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["media"]["codec"] and summary["media"]["width"] == 260
    assert summary["backend"]["name"] == "mediapipe"
    assert summary["calibration"]["pitch_deg"] == 40 and summary["calibration"]["method"] == "given"
    assert summary["frames"]["total"] == len(table.times_s)
    assert summary["frames"]["valid"] == int(table.valid.sum())
    assert set(summary["angles"]) == set(ANGLE_NAMES)
    assert summary["synthetic"] is False
    assert len(list((out / "overlays").glob("*.png"))) >= 3
    assert (out / "angles.png").stat().st_size > 10_000
    assert "100%" in proc.stderr  # the progress bar ran to the end


def test_gpu_backend_without_its_package_is_one_clear_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    clip = make_clip(tmp_path / "c.mp4", duration_s=3.5)
    monkeypatch.setenv("BBT_POSE_BACKEND", "sam3d_body")
    monkeypatch.setenv("BBT_SAM3D_BODY_CHECKPOINT", str(tmp_path / "missing.ckpt"))
    proc = bbt("analyze", str(clip), "--hand", "right", "--pitch", "0")
    assert_one_line_error(proc, "SAM 3D Body")
