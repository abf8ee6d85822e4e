"""Real footage through the movement analysis: a seated man grasps a cube and moves it
(../shared/media, MediaPipe on the real pixels). Skips when the media folder is absent."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from worker.pipeline import analysis, movement

pytestmark = pytest.mark.slow
CLIP = (
    Path(__file__).resolve().parents[2].parent
    / "shared"
    / "media"
    / ("seated_reach_grasp_cube_aruco.mp4")
)


def test_one_grasp_and_move_is_one_cycle_with_the_grasp_where_the_hand_closes() -> None:
    if not CLIP.is_file():
        pytest.skip(f"{CLIP} not present")
    result = analysis.analyze(CLIP, "right")
    res = movement.analyse_pose(result.pose)
    assert res.transports == 1 and len(res.cycles) == 1, res.as_dict()
    c = res.cycles[0]
    # In the clip the hand leaves rest at about 1.5 s, opens on the way, reaches the cube at
    # about 2.0-2.1 s and holds it by 2.6 s; the cube then crosses to the right.
    assert 1.6 <= c["grasp_start_s"] <= 2.4 and 2.0 <= c["grasp_end_s"] <= 2.8
    assert c["start_s"] >= 1.0
    assert c["end_s"] > c["release_end_s"] >= c["release_start_s"] >= c["grasp_end_s"]


RTG = CLIP.parent / "reach_to_grasp_openpose2d"
SHOULDER_M = 0.38  # pixels to metres: a typical adult shoulder width


def _openpose_track(path: Path) -> movement.HandTrack:
    """A dataset trial (OpenPose 2D, ~60 Hz, right hand) as a HandTrack: palm centre and
    aperture from the 2D hand points, pixels scaled to metres by the shoulder width."""
    import csv

    from worker.pipeline.movement.signals import fill_gaps

    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))

    def col(key: str) -> np.ndarray:
        return np.array([float(r[key]) for r in rows])

    def point(name: str) -> np.ndarray:
        xy = np.stack([col(f"{name}.x"), col(f"{name}.y")], axis=1)
        xy[col(f"{name}.prob") <= 0.1] = np.nan  # OpenPose writes 0, 0, 0 when it failed
        return xy

    t = col("Time")
    knuckles = ("RPalmBase", "RIndex1Knuckles", "RMiddle1Knuckles", "RRing1Knuckles",
                "RPinky1Knuckles")  # fmt: skip
    pts = np.stack([point(n) for n in knuckles])
    seen = np.isfinite(pts[..., 0]).any(axis=0)
    palm = np.full((len(t), 2), np.nan)
    palm[seen] = np.nanmean(pts[:, seen], axis=0)
    scale = SHOULDER_M / np.nanmedian(
        np.linalg.norm(point("RShoulder") - point("LShoulder"), axis=1)
    )
    pos = np.c_[palm * scale, np.zeros(len(t))]
    span = np.linalg.norm(point("RPalmBase") - point("RMiddle1Knuckles"), axis=1)
    aperture = np.linalg.norm(point("RThumb4FingerTip") - point("RIndex4FingerTip"), axis=1) / span
    return movement.HandTrack(t, fill_gaps(t, pos), fill_gaps(t, aperture),
                              np.isfinite(pos).all(axis=1), "right")  # fmt: skip


@pytest.mark.parametrize("trial", ["P1_S_01", "P1_L_01", "P1_S_02", "P4_S_01"])
def test_reach_onset_and_end_of_real_reach_to_grasp_trials(trial: str) -> None:
    """Annotated reach onset / end (RtG_onset_end.csv) against the cycle start and the grasp
    start, through the same phase code. Measured (2026-12, no parameter fitted to these
    trials, but they were looked at while fixing the speed fallback): onset -0.16 to -0.18 s,
    end -0.07 to -0.15 s (we call the movement earlier than the dataset's annotation)."""
    import csv

    if not RTG.is_dir():
        pytest.skip(f"{RTG} not present")
    with (RTG / "RtG_onset_end.csv").open(newline="") as fh:
        truth = {r["Movement"]: r for r in csv.DictReader(fh)}[f"{trial}.csv"]
    res = movement.analyse(_openpose_track(RTG / f"{trial}.csv"))
    assert res.transports == 1 and len(res.cycles) == 1
    c = res.cycles[0]
    assert abs(c["start_s"] - float(truth["RtG onset"])) < 0.25
    assert abs(c["grasp_start_s"] - float(truth["RtG end"])) < 0.25
