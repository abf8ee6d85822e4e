"""The synthetic BBT generator: known angles, per-subject variation, the folder it writes."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from worker.pipeline import artifacts, synth
from worker.pipeline.kinematics import N_FINGER


def _index_with_hand(seed: int, hand: str) -> int:
    return next(i for i in range(200) if synth.make_subject(seed, i).hand == hand)


@pytest.mark.parametrize("hand", ["right", "left"])
def test_kinematics_recovers_the_driving_angles(hand: str) -> None:
    rec = synth.synthetic_recording(3, _index_with_hand(3, hand), duration_s=10.0)
    assert rec.subject.hand == hand == rec.pose.hand
    ok = rec.angles.valid
    assert rec.angles.values.shape == (220, 18) and 0.9 < ok.mean() < 1.0  # a few dropouts
    got = rec.angles.values[ok]
    finger_err = np.median(np.abs(got[:, :N_FINGER] - rec.drive_finger[ok]), axis=0)
    assert finger_err.max() < 2.5  # only pose-like keypoint noise in between
    elbow = rec.drive[ok, synth.CHANNEL["elbow"]]
    wrist = rec.drive[ok, synth.CHANNEL["wrist"]]
    assert np.median(np.abs(got[:, 15] - elbow)) < 1.0
    assert np.median(np.abs(got[:, 16] - wrist)) < 2.0
    trunk = np.abs(rec.drive[ok, synth.CHANNEL["trunk"]])
    assert np.median(np.abs(got[:, 17] - trunk)) < 2.0  # gravity-aligned through the pitch
    shoulder = rec.drive[ok, synth.CHANNEL["shoulder"]]
    assert np.median(np.abs(got[:, 14] - shoulder)) < 5.0


def test_the_tested_hand_can_be_forced() -> None:
    index = _index_with_hand(5, "right")
    rec = synth.synthetic_recording(5, index, duration_s=3.0, hand="left")
    assert rec.subject.hand == rec.pose.hand == "left"
    same = synth.synthetic_recording(5, index, duration_s=3.0)
    ok = rec.angles.valid & same.angles.valid
    diff = np.abs(rec.angles.values[ok] - same.angles.values[ok])
    assert np.median(diff) < 1.5  # mirrored body, same angles up to keypoint noise


def test_subjects_differ_across_seeds_and_repeat_within_one() -> None:
    a, b = synth.make_subject(1, 0), synth.make_subject(2, 0)
    assert a.subject_id != b.subject_id
    assert not np.allclose(a.key_offset, b.key_offset)
    again = synth.synthetic_recording(1, 0, duration_s=5.0)
    np.testing.assert_array_equal(
        again.angles.values, synth.synthetic_recording(1, 0, duration_s=5.0).angles.values
    )


def test_conditions_change_what_they_say() -> None:
    healthy = synth.synthetic_recording(4, 0, duration_s=20.0)
    med = lambda rec, col: float(np.median(rec.angles.values[rec.angles.valid, col]))  # noqa: E731
    trunk = synth.synthetic_recording(4, 0, "trunk_compensation", 1.0, duration_s=20.0)
    assert med(trunk, 17) > med(healthy, 17) + 15
    elbow = synth.synthetic_recording(4, 0, "reduced_elbow_extension", 1.0, duration_s=20.0)
    assert np.percentile(elbow.angles.values[elbow.angles.valid, 15], 5) > 90
    fingers = synth.synthetic_recording(4, 0, "flexed_fingers", 1.0, duration_s=20.0)
    assert med(fingers, 0) > med(healthy, 0) + 20
    slow = synth.synthetic_recording(4, 0, "slow_cycles", 1.0, duration_s=20.0)
    assert slow.subject.period_s == healthy.subject.period_s  # same person, slower cycles
    with pytest.raises(ValueError, match="unknown condition"):
        synth.synthetic_recording(4, 0, "no_such_thing", 1.0)


def test_write_synthetic_set_writes_analysis_folders_labelled_synthetic(tmp_path) -> None:
    manifest = synth.write_synthetic_set(
        tmp_path, subjects=2, condition="flexed_fingers", severity=0.5, seed=9, duration_s=4.0
    )
    with manifest.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == synth.MANIFEST_COLUMNS
    assert {r["subject_id"] for r in rows} == {"synth-9-000", "synth-9-001"}
    assert all(r["condition"] == "flexed_fingers" and r["synthetic"] == "1" for r in rows)
    folder = tmp_path / rows[0]["folder"]
    table = artifacts.read_angles(folder)
    assert table.values.shape == (88, 18)
    summary = json.loads((folder / artifacts.SUMMARY_JSON).read_text())
    assert summary["synthetic"] is True and summary["schema"] == artifacts.SCHEMA
    assert summary["synthetic_info"]["condition"] == "flexed_fingers"
    assert summary["frames"]["total"] == 88
    with np.load(folder / artifacts.KEYPOINTS_NPZ) as npz:
        assert bool(npz["synthetic"]) and npz["hand_world"].shape == (88, 21, 3)
    assert (folder / "angles.png").stat().st_size > 1000
    assert "synth" in folder.name


def test_write_synthetic_set_refuses_unknown_condition(tmp_path) -> None:
    with pytest.raises(ValueError, match="unknown condition"):
        synth.write_synthetic_set(tmp_path, 1, "limp", 0.5, 0)
