"""Moving fingers and arms through the filter: known trajectories, known peak speeds (SYNTHETIC).

Depth noise matched to real resting hands (1 mm, ``bench_filtering.matched_noise``), 2 mm on the
body. The slow gate's thresholds were chosen on the bench's draws (``random_angles`` from
``default_rng(11)``); these tests use other hands (seeds 30-39).
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.pipeline.test_filtering import FS, INDEX_PIP, _closing, hand_sequence
from tests.skeletons import random_angles
from worker.pipeline import filtering
from worker.pipeline import filtering_slow as slow
from worker.pipeline.filtering import FilterParams
from worker.pipeline.kinematics import BODY_INDEX, KinematicsParams, arm_angles, compute_angles
from worker.pipeline.pose.base import PoseSequence

SEEDS = range(30, 40)
OFF = FilterParams(slow_gate=False)  # revision 5: 6 Hz wherever the 2D is not still
ALWAYS = FilterParams(slow_rel=1e9)  # the lower cutoffs everywhere: what the gate prevents


def _peak(x: np.ndarray, w: int) -> float:
    """Fastest change of x (T,) over w frames, degrees."""
    return float(np.nanmax(np.abs(x[w:] - x[:-w])))


def _range(x: np.ndarray) -> float:
    return float(np.nanpercentile(x, 99.5) - np.nanpercentile(x, 0.5))


def _ramp(seed: int, secs: float) -> tuple[PoseSequence, np.ndarray]:
    """Index PIP 10° -> 40° over ``secs`` (raised cosine) from 2 s, in 8 s, 1 mm depth noise."""
    T = int(8 * FS)
    pip = 10.0 + _closing(T, int(2 * FS), secs, 0.0, 30.0)
    base = random_angles(np.random.default_rng(seed))
    return hand_sequence([dict(base, index_pip=float(p)) for p in pip], 0.001, seed=seed), pip


def _ramp_kept(secs: float, fp: FilterParams) -> tuple[int, int]:
    """Of the 10 hands, how many keep the ramp's peak speed over a quarter of it, and its range
    (p0.5-p99.5), within 10 %."""
    w = round(FS * secs / 4)
    peaks = ranges = 0
    for seed in SEEDS:
        seq, pip = _ramp(seed, secs)
        got = compute_angles(seq, 0.0, params=KinematicsParams(filtering=fp)).values[:, INDEX_PIP]
        peaks += abs(_peak(got, w) / _peak(pip, w) - 1) <= 0.10
        ranges += abs(_range(got) / np.ptp(pip) - 1) <= 0.10
    return peaks, ranges


@pytest.mark.parametrize("secs", [1.5, 3.0])
def test_a_slow_flexion_keeps_its_peak_speed_and_range(secs: float) -> None:
    # 6 Hz passes the depth noise wherever the 2D finger moves: on a slow flexion that noise
    # outgrows the movement's own quarter-second changes. Two of the ten hands see the
    # flexion barely in 2D (a few px over the whole ramp): the still gate's 0.5 Hz holds them.
    peaks, ranges = _ramp_kept(secs, FilterParams())
    assert peaks >= 8 and ranges >= 8
    old_peaks, _ = _ramp_kept(secs, OFF)
    assert old_peaks <= 5


def test_a_fast_closure_keeps_its_peak_speed_with_2d_jitter() -> None:
    # 50° in 0.2 s and back 1.4 s later; 0.3 px of 2D jitter besides the depth noise: the
    # gate must see the closure and keep 6 Hz around it.
    T = 110
    pip = 10.0 + _closing(T, 30, 0.2, 0.0, 50.0) - _closing(T, 60, 0.2, 0.0, 50.0)
    for seed in SEEDS[:5]:
        base = random_angles(np.random.default_rng(seed))
        seq = hand_sequence([dict(base, index_pip=float(p)) for p in pip], 0.001, seed=seed)
        jitter = np.random.default_rng(seed + 100).normal(0.0, 0.3, seq.hand_image.shape)
        seq = PoseSequence(**{**seq.__dict__, "hand_image": seq.hand_image + jitter})
        got = [compute_angles(seq, 0.0, params=KinematicsParams(filtering=fp)).values[:, INDEX_PIP]
               for fp in (FilterParams(), ALWAYS)]  # fmt: skip
        assert _peak(got[0], 5) == pytest.approx(_peak(pip, 5), rel=0.10)
        assert _peak(got[1], 5) < 0.6 * _peak(pip, 5)  # a 2 Hz low-pass would flatten it


def _arm(seed: int, elbow: np.ndarray, shoulder: np.ndarray, fp: FilterParams) -> np.ndarray:
    """(T, 2) filtered shoulder and elbow angles of a body moved along the known ones, 2 mm
    noise on every body coordinate (3D and the 2D image alike)."""
    base = random_angles(np.random.default_rng(seed))
    pairs = zip(elbow, shoulder, strict=True)
    frames = [dict(base, elbow=float(e), shoulder=float(s)) for e, s in pairs]
    seq = hand_sequence(frames, 0.0, seed=seed, body_noise_m=0.002)
    body = filtering.filter_body(seq.body_world, seq.body_image, np.ones(len(frames), bool), FS, fp)
    hand = seq.hand_world - seq.hand_world[:, :1] + body[:, BODY_INDEX["right_wrist"]][:, None]
    return arm_angles(body, hand[:, 9], "right")[:, :2]


def test_an_arm_cycle_keeps_its_peak_speed() -> None:
    # A 2 s transfer cycle: elbow 40-100°, shoulder 23-47°; peak over a quarter of each 1 s
    # movement (as the bench).
    t = np.arange(int(8 * FS)) / FS
    elbow, shoulder = 70 + 30 * np.sin(np.pi * t), 35 + 12 * np.sin(np.pi * t + 1.0)
    w = round(FS / 4)

    def worst(fp: FilterParams) -> float:
        arms = [_arm(seed, elbow, shoulder, fp) for seed in SEEDS]
        return max(abs(_peak(a[:, i], w) / _peak(x, w) - 1)
                   for a in arms for i, x in enumerate((shoulder, elbow)))  # fmt: skip

    assert worst(FilterParams()) <= 0.06
    assert worst(OFF) > 0.10  # 6 Hz: the body noise adds to the peak


def test_a_quick_reach_keeps_its_peak_speed() -> None:
    # Elbow 60 -> 110° and shoulder 35 -> 55° in 0.3 s, back 2.3 s later: the body gate keeps
    # 6 Hz around it (the lower cutoffs everywhere would lose 10 % or more).
    T = int(8 * FS)
    elbow = 60 + _closing(T, 60, 0.3, 0, 50) - _closing(T, 110, 0.3, 0, 50)
    shoulder = 35 + _closing(T, 60, 0.3, 0, 20) - _closing(T, 110, 0.3, 0, 20)
    for seed in SEEDS[:5]:
        got, always = (_arm(seed, elbow, shoulder, fp) for fp in (FilterParams(), ALWAYS))
        for i, x in enumerate((shoulder, elbow)):
            assert _peak(got[:, i], 3) == pytest.approx(_peak(x, 3), rel=0.10)
            assert _peak(always[:, i], 3) < 0.9 * _peak(x, 3)


def test_the_gate_keeps_a_slow_signal_and_refuses_near_a_step() -> None:
    # kept: 2D keypoints (T, 1, 2) px; a 0.25 Hz sine loses nothing at 1 Hz, a step does.
    t = np.arange(120) / FS
    sine = np.stack([20 * np.sin(2 * np.pi * 0.25 * t), 0 * t], axis=1)[:, None]
    step = np.stack([np.where(t < 2.7, 0.0, 20.0), 0 * t], axis=1)[:, None]
    for x, want in ((sine, True), (step, False)):
        fast, low = (filtering.lowpass(x.reshape(120, 2), FS, c, 4).reshape(x.shape)
                     for c in (6.0, 1.0))  # fmt: skip
        got = slow.kept(fast, low, 9, 0.05, 0.0)
        assert got[20:100].all() if want else not got[55:65].any()
    assert slow.kept(fast, low, 9, 0.05, 100.0).all()  # below the floor (px) all is kept
    # eased: 1 inside, linear ramps of the window inside the run, 0 outside
    ok = np.r_[np.zeros(10, bool), np.ones(20, bool), np.zeros(10, bool)]
    w = slow.eased(ok, 5)
    assert (w[:10] == 0).all() and (w[30:] == 0).all() and (w[14:26] == 1).all()
    np.testing.assert_allclose(w[10:14], [0.2, 0.4, 0.6, 0.8])


def test_settings_stored_before_the_slow_gate_read_as_without_it() -> None:
    new_keys = {f for f in FilterParams().as_dict() if f.startswith(("slow_", "slower_", "body_"))}
    rev5 = {k: v for k, v in FilterParams(revision=5).as_dict().items()
            if k not in new_keys | {"still_trim"}}  # fmt: skip
    was = FilterParams(revision=5, slow_gate=False)
    assert filtering.settings_from(rev5) == was == filtering.settings_of({"filtering": rev5})
    assert filtering.settings_from(rev5) != FilterParams()  # such a reference is refused
    assert FilterParams().revision >= 6 and FilterParams().slow_gate
    new = FilterParams(slow_cutoff_hz=1.5, body_slower_hz=0.0)
    assert filtering.settings_from({**new.as_dict(), "noise_deg": {}}) == new


def test_without_2d_evidence_nothing_is_filtered_harder() -> None:
    # A backend without image keypoints (zeros): no sign of slowness, 6 Hz as before.
    t = np.arange(88) / FS
    elbow, shoulder = 70 + 30 * np.sin(np.pi * t), 35 + 12 * np.sin(np.pi * t + 1.0)
    frames = [dict(random_angles(np.random.default_rng(30)), elbow=float(e), shoulder=float(s))
              for e, s in zip(elbow, shoulder, strict=True)]  # fmt: skip
    seq = hand_sequence(frames, 0.001, seed=30, body_noise_m=0.002)
    ok = np.ones(88, bool)
    got, old = (filtering.filter_body(seq.body_world, 0 * seq.body_image, ok, FS, fp)
                for fp in (FilterParams(), OFF))  # fmt: skip
    np.testing.assert_array_equal(got, old)
    hand = [filtering.filter_hand(seq.hand_world, 0 * seq.hand_image, ok, FS, fp)
            for fp in (FilterParams(), OFF)]  # fmt: skip
    np.testing.assert_array_equal(hand[0], hand[1])
