"""Per-phase deviation (D / B within a phase) with known answers on synthetic recordings."""

from __future__ import annotations

import numpy as np

from worker.pipeline import movement, synth
from worker.pipeline.movement.phase_scores import OUTSIDE, phase_deviation, phase_labels


def _labelled(seed: int, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(values (n, 18), labels (n,), frame numbers) of a healthy recording's valid frames."""
    rec = synth.synthetic_recording(seed, index, duration_s=20.0)
    res = movement.analyse_pose(rec.pose, rec.pitch_deg)
    labels = phase_labels(rec.angles.times_s, res.cycles)
    ok = rec.angles.valid & (labels != OUTSIDE)
    return rec.angles.values[ok], labels[ok], np.flatnonzero(ok)


def test_phase_labels_follow_the_cycle_boundaries() -> None:
    t = np.arange(10) / 10
    cycle = {"start_s": 0.1, "grasp_start_s": 0.3, "grasp_end_s": 0.4, "release_start_s": 0.6,
             "release_end_s": 0.7, "end_s": 0.9}  # fmt: skip
    np.testing.assert_array_equal(phase_labels(t, [cycle]), [-1, 0, 0, 1, 2, 2, 3, 4, 4, -1])


def test_a_deviation_in_one_phase_shows_in_that_phase_only() -> None:
    healthy = [_labelled(300, i) for i in range(6)]
    hv = np.concatenate([v for v, _, _ in healthy])
    hl = np.concatenate([lab for _, lab, _ in healthy])
    hs = np.concatenate([np.full(len(v), i) for i, (v, _, _) in enumerate(healthy)])
    values, labels, _ = _labelled(301, 0)  # a held-out healthy subject
    same = phase_deviation(values, labels, hv, hs, hl)
    assert all(0.7 < same[p]["score"] < 1.4 for p in movement.PHASES), same
    bent = values.copy()
    bent[labels == 1, 17] += 25.0  # the trunk leans 25° more, during the grasp only
    dev = phase_deviation(bent, labels, hv, hs, hl)
    assert dev["grasp"]["score"] > 1.4 > 1.1 * same["grasp"]["score"]
    for p in ("reach", "transport", "return"):
        assert dev[p]["score"] == same[p]["score"]
    few = phase_deviation(values[:5], labels[:5], hv, hs, hl)
    assert all(v["score"] is None for v in few.values())
