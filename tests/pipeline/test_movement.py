"""Transfer cycles, phases, block count and smoothness, against known answers.

Synthetic recordings (``bbt synth``, in memory) carry the truth their generator used:
``truth.transports`` and every attempt's phase boundaries.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from worker.pipeline import movement, synth
from worker.pipeline.movement import BOUNDARIES, smoothness
from worker.pipeline.movement.signals import HandTrack, image_lateral, partition_from_corners

FPS = synth.FPS
CONDITIONS = ["healthy", *synth.CONDITIONS]


def _errors(rec: synth.SyntheticRecording, res: movement.MovementResult) -> list[list[float]]:
    """Boundary errors (frames) of each truth attempt inside the recording, matched by its
    grasp end to the nearest detected cycle."""
    out = []
    for c in rec.truth["cycles"]:
        if not c["inside"] or not res.cycles:
            continue
        best = min(res.cycles, key=lambda d: abs(d["grasp_end_s"] - c["grasp_end_s"]))
        if abs(best["grasp_end_s"] - c["grasp_end_s"]) < 0.3:
            out.append([(best[b] - c[b]) * FPS for b in BOUNDARIES])
    return out


@pytest.fixture(scope="module")
def runs() -> list[tuple[str, synth.SyntheticRecording, movement.MovementResult]]:
    out = []
    for condition in CONDITIONS:
        for seed in range(3):
            rec = synth.synthetic_recording(70 + seed, seed, condition, 1.0, duration_s=30.0)
            out.append((condition, rec, movement.analyse_pose(rec.pose, rec.pitch_deg)))
    return out


def test_transports_within_one_of_the_truth_on_95_percent(runs) -> None:
    hits = [abs(res.transports - rec.truth["transports"]) <= 1 for _, rec, res in runs]
    assert np.mean(hits) >= 0.95, [(c, r.truth["transports"], m.transports) for c, r, m in runs]
    failed = [(rec, res) for c, rec, res in runs if c == "failed_grasps"]
    for rec, res in failed:  # the count has something to miss, and does not count it
        assert rec.truth["attempts"] - rec.truth["transports"] >= 3
        assert res.transports < len(res.cycles)


def test_phase_boundaries_within_two_frames_median(runs) -> None:
    errs = np.array([e for _, rec, res in runs for e in _errors(rec, res)])
    assert len(errs) > 400
    assert np.median(np.abs(errs)) <= 2.0
    per_boundary = np.median(np.abs(errs), axis=0)
    assert per_boundary.max() <= 2.5, dict(zip(BOUNDARIES, per_boundary, strict=True))


def test_sparc_orders_healthy_above_jerky(runs) -> None:
    def med(condition: str, key: str) -> float:
        vals = [c[key] for k, _, r in runs if k == condition for c in r.cycles if c["completed"]]
        return float(np.median(vals))

    assert med("healthy", "sparc") > med("jerky_movement", "sparc") + 0.15
    assert med("healthy", "ldlj") > med("jerky_movement", "ldlj")
    assert med("slow_cycles", "duration_s") > 1.8 * med("healthy", "duration_s")


def test_cycle_fields_are_complete_and_ordered(runs) -> None:
    _, _rec, res = runs[0]
    out = res.as_dict()
    assert json.loads(json.dumps(out)) == out
    assert out["transports"] == res.transports and out["method"] == "aperture"
    for c in res.cycles:
        bounds = [c[b] for b in BOUNDARIES]
        assert bounds == sorted(bounds)
        assert sum(c["phases_s"].values()) == pytest.approx(c["duration_s"], abs=0.01)
        assert 0.3 < c["peak_speed_m_s"] < 5 and 0.05 < c["path_length_m"] < 2
        assert c["sparc"] < 0 and c["ldlj"] < 0 and c["clearance_m"] is None


def test_sparc_and_ldlj_of_a_minimum_jerk_reach() -> None:
    fs = 200.0
    tau = np.linspace(0, 1, 201)
    v = 30 * tau**2 - 60 * tau**3 + 30 * tau**4  # minimum-jerk speed, 1 s, unit distance
    assert smoothness.log_dimensionless_jerk(v[:, None], fs) == pytest.approx(
        -math.log(720 / 1.875**2), abs=0.1
    )
    one = smoothness.sparc(v, fs)
    assert -1.7 < one < -1.3
    two = smoothness.sparc(np.r_[v, v], fs)  # two submovements: less smooth
    assert two < one - 0.3
    assert math.isnan(smoothness.sparc(np.zeros(20), fs))


def _track(pos: np.ndarray, aperture: np.ndarray | None = None) -> HandTrack:
    t = np.arange(len(pos)) / FPS
    ap = np.full(len(pos), np.nan) if aperture is None else aperture
    return HandTrack(t, pos, ap, np.ones(len(pos), bool), "right")


def test_a_resting_hand_counts_nothing_and_says_why() -> None:
    rng = np.random.default_rng(0)
    res = movement.analyse(_track(rng.normal(0, 0.002, (400, 3))))
    assert res.transports == 0 and res.cycles == [] and "hardly moved" in res.reason
    assert movement.analyse(_track(np.zeros((4, 3)))).reason  # too short
    res = movement.analyse(_track(np.full((100, 3), np.nan)))
    assert res.transports == 0 and res.reason


def test_moving_without_ever_crossing_is_less_than_one_transfer() -> None:
    t = np.arange(300) / FPS
    pos = np.c_[np.zeros(300), 0.1 * np.sin(2 * np.pi * t), np.zeros(300)]  # up-down only
    res = movement.analyse(_track(pos))
    assert res.transports == 0 and res.reason


def test_wrong_hand_and_moving_camera_are_reported() -> None:
    rec = synth.synthetic_recording(5, 0, duration_s=12.0)
    other = "left" if rec.pose.hand == "right" else "right"
    # The resting hand labelled as the tested one: no hand model output near that wrist.
    nan_hand = np.full_like(rec.pose.hand_world, np.nan)
    swapped = replace(rec.pose, hand=other, hand_world=nan_hand, hand_image=nan_hand[..., :2])
    res = movement.analyse_pose(swapped, rec.pitch_deg)
    assert res.transports == 0 and f"was the {rec.pose.hand} hand the one tested" in res.reason
    assert not movement.analyse_pose(rec.pose, rec.pitch_deg).as_dict()["camera_moving"]
    pan = np.linspace(0, 600, len(rec.pose))[:, None, None] * np.array([1.0, 0.3])
    moved = replace(rec.pose, body_image=rec.pose.body_image + pan)
    out = movement.analyse_pose(moved, rec.pitch_deg).as_dict()
    assert out["camera_moving"] and out["transports"] > 5


def test_partition_from_box_corners() -> None:
    corners = [[100, 400], [637, 400], [637, 460], [100, 460]]  # 537 px long: 1000 px/m
    part = partition_from_corners(corners)
    assert part is not None and part.px_per_m == pytest.approx(1000)
    np.testing.assert_allclose(part.a_px[0], 368.5) and np.testing.assert_allclose(
        part.b_px[0], 368.5
    )
    lat = image_lateral(np.array([[268.5, 430.0], [468.5, 430.0]]), part, "right")
    np.testing.assert_allclose(lat, [-0.1, 0.1])
    np.testing.assert_allclose(image_lateral(np.array([[268.5, 430.0]]), part, "left"), [0.1])
    assert partition_from_corners([]) is None and partition_from_corners([[0, 0]] * 4) is None


def test_synth_writes_truth_and_movement_json(tmp_path: Path) -> None:
    from app.cli import main

    manifest = synth.write_synthetic_set(tmp_path, 1, "failed_grasps", 1.0, 4, 15.0, plot=False)
    folder = next(p for p in manifest.parent.iterdir() if p.is_dir())
    summary = json.loads((folder / "summary.json").read_text())
    truth = summary["truth"]
    assert truth["transports"] < truth["attempts"]
    assert set(truth["cycles"][0]) >= {*BOUNDARIES, "completed"}
    written = movement.read_movement(folder)
    assert abs(written["transports"] - truth["transports"]) <= 1
    (folder / movement.MOVEMENT_JSON).unlink()
    assert main(["movement", str(folder)]) == 0
    assert movement.read_movement(folder)["transports"] == written["transports"]
    assert main(["movement", str(tmp_path / "nope")]) == 2


def test_a_located_box_places_the_partition_and_gives_clearance() -> None:
    from worker.pipeline.movement.signals import hand_track, lowest_point

    rec = synth.synthetic_recording(81, 1, duration_s=30.0)
    details = {"box_corners_px": rec.box_corners_px.tolist()}
    res = movement.analyse_pose(rec.pose, rec.pitch_deg, details=details)
    assert res.partition == "box" and abs(res.transports - rec.truth["transports"]) <= 1
    crossed = [c["crossed_partition"] for c in res.cycles if c["completed"]]
    assert np.mean(crossed) > 0.8
    clear = [
        c["clearance_m"] for c in res.cycles if c["completed"] and c["clearance_m"] is not None
    ]
    assert len(clear) >= 0.8 * res.transports
    # The same height measured from the generator's own box: the lowest hand point over the
    # partition against the partition's top (approximate: image-plane partition, 3 cm band).
    track, low = hand_track(rec.pose, rec.pitch_deg), lowest_point(rec.pose, rec.pitch_deg)
    over = np.abs(track.position[:, 0] - rec.truth["box"]["partition_x_m"]) < 0.03
    expected = float(np.median(rec.truth["box"]["partition_top_y_m"] - low[over]))
    assert abs(float(np.median(clear)) - expected) < 0.06
