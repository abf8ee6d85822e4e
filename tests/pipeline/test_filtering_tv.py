"""The angles' holds flattened by total variation (``filtering_tv``): known answers (SYNTHETIC).

``hold_tv``'s settings were chosen on the bench's hands (``random_angles`` from
``default_rng(11)``, noise seeds 10-17); the grasp cycles here use other hands (seeds 30-39).
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.pipeline.test_filtering import FS, IMAGE_NOISE_PX, INDEX_PIP, _closing, hand_sequence
from tests.skeletons import random_angles
from worker.pipeline import filtering
from worker.pipeline import filtering_tv as tv
from worker.pipeline.filtering import FilterParams
from worker.pipeline.kinematics import KinematicsParams, compute_angles, finger_angles

SEEDS = range(30, 40)


def test_tv_denoise_moves_each_side_of_a_step_by_lambda_over_its_length() -> None:
    y = np.r_[np.zeros(10), np.ones(10)][:, None]
    np.testing.assert_allclose(tv.tv_denoise(y, 1.0)[:, 0], np.r_[[0.1] * 10, [0.9] * 10],
                               atol=1e-3)  # fmt: skip
    merged = tv.tv_denoise(y, 6.0, iterations=1000)  # 20 frames tied settle more slowly
    np.testing.assert_allclose(merged[:, 0], 0.5, atol=1e-3)  # the two sides meet: the mean
    untied = np.ones((19, 1))
    untied[9] = 0.0  # no λ across the step: each side is flat already
    np.testing.assert_allclose(tv.tv_denoise(y, untied), y, atol=1e-9)
    ramp = np.linspace(0.0, 5.0, 20)[:, None]  # monotone: only its ends move, by λ / 1 frame
    got = tv.tv_denoise(ramp, 0.05)
    np.testing.assert_allclose(got[3:-3], ramp[3:-3], atol=1e-6)


def test_bend_to_sets_each_angle_and_keeps_bone_lengths_and_the_root() -> None:
    rng = np.random.default_rng(0)
    chain = np.cumsum(rng.normal(0.0, 0.03, (50, 5, 3)), axis=1)
    target = np.clip(tv.chain_angles(chain) + rng.normal(0.0, 5.0, (50, 3)), 1.0, 179.0)
    got = tv.bend_to(chain, target)
    np.testing.assert_allclose(tv.chain_angles(got), target, atol=1e-9)
    length = [np.linalg.norm(np.diff(c, axis=1), axis=-1) for c in (got, chain)]
    np.testing.assert_allclose(length[0], length[1], atol=1e-12)
    np.testing.assert_array_equal(got[:, :2], chain[:, :2])  # wrist and MCP: the wrist angle
    # The kinematics' own angles agree with chain_angles (the index finger's three).
    hand = np.zeros((50, 21, 3))
    hand[:, [0, 5, 6, 7, 8]] = got
    np.testing.assert_allclose(finger_angles(hand)[:, :3], target, atol=1e-9)


def test_shape_steps_ignore_a_turn_and_see_a_bend() -> None:
    t = np.arange(10)[:, None]
    pts = np.array([[0.0, 0.0], [30.0, 0.0], [50.0, 0.0]])
    turn = np.stack([pts @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
                     for a in 0.1 * t[:, 0]]) + 3.0 * t[:, None]  # fmt: skip
    np.testing.assert_allclose(tv.shape_steps(turn, 2)[1:-1], 0.0, atol=1e-9)
    bend = np.repeat(pts[None], 10, axis=0)
    bend[:, 2, 0] = 50.0 - 2.0 * t[:, 0]  # the tip comes 2 px a frame closer
    assert np.all(tv.shape_steps(bend, 2)[1:-1] > 1.0)


def test_flatten_holds_flattens_a_still_shape_and_leaves_a_moving_one() -> None:
    rng = np.random.default_rng(1)
    T = 40
    chain = np.tile(np.array([[0.0, 0, 0], [0.09, 0, 0], [0.13, 0.01, 0], [0.155, 0.025, 0],
                              [0.17, 0.04, 0]]), (T, 1, 1))  # fmt: skip
    noisy = chain.copy()
    noisy[:, 1:, 2] += rng.normal(0.0, 0.002, (T, 4))  # depth noise
    fast = filtering.lowpass(noisy.reshape(T, -1), FS, 6.0, 4).reshape(noisy.shape)  # 6 Hz
    still = chain[..., :2] * 1000.0
    flat = tv.flatten_holds(fast, noisy, still, 1.25, still_px=1.0)
    angles = [tv.chain_angles(x) for x in (fast, flat)]
    step = [np.median(np.abs(np.diff(a, axis=0)), axis=0) for a in angles]
    assert np.all(step[0] > 0.1) and np.all(step[1] < 0.01)  # plateaus
    assert np.all(np.std(angles[1], axis=0) < 0.7 * np.std(angles[0], axis=0))
    np.testing.assert_allclose(np.mean(angles[1], axis=0), np.mean(angles[0], axis=0), atol=0.1)
    moving = still.copy()
    moving[:, 4, 1] += 10.0 * np.arange(T)  # the 2D tip moves 10 px a frame: not a hold
    np.testing.assert_allclose(tv.flatten_holds(fast, noisy, moving, 1.25, still_px=1.0), fast)
    np.testing.assert_array_equal(tv.flatten_holds(fast, noisy, still, 0.0, 1.0), fast)


def _grasp_cycle_range(seed: int, fp: FilterParams) -> float:
    """Index PIP's p0.5-p99.5 range / the known one in 1 s grasp cycles (close 0.2 s, hold
    0.3 s, open 0.2 s, hold 0.3 s) with 1 mm depth noise and the real resting 2D jitter."""
    T = int(8 * FS)
    pip = np.full(T, 10.0)
    for start in np.arange(0.3, 7.0, 1.0):
        i = int(start * FS)
        pip += _closing(T, i, 0.2, 0.0, 50.0) - _closing(T, i + int(0.5 * FS), 0.2, 0.0, 50.0)
    base = random_angles(np.random.default_rng(seed))
    seq = hand_sequence([dict(base, index_pip=float(p)) for p in pip], 0.001, seed, 0.002,
                        IMAGE_NOISE_PX)  # fmt: skip
    got = compute_angles(seq, 0.0, params=KinematicsParams(filtering=fp)).values[:, INDEX_PIP]
    return float((np.nanpercentile(got, 99.5) - np.nanpercentile(got, 0.5)) / np.ptp(pip))


def test_a_fast_grasp_cycle_keeps_its_range() -> None:
    # The 0.3 s holds are too short to be called still or slow from the 2D: 6 Hz keeps their
    # depth noise and the range counts it as motion; their angles' TV flattens it.
    got = [_grasp_cycle_range(seed, FilterParams()) for seed in SEEDS]
    old = [_grasp_cycle_range(seed, FilterParams(hold_tv=0.0)) for seed in SEEDS]
    assert max(got) <= 1.10 and min(got) >= 0.95  # not flattened either (1.02-1.07)
    assert max(old) > 1.15 and np.mean(old) - np.mean(got) > 0.05  # 6 Hz alone: 1.06-1.21


def test_settings_stored_before_the_holds_read_as_without_them() -> None:
    new_keys = {f for f in FilterParams().as_dict() if f.startswith("hold_")}
    rev6 = {k: v for k, v in FilterParams(revision=6).as_dict().items() if k not in new_keys}
    was = FilterParams(revision=6, hold_tv=0.0)
    assert filtering.settings_from(rev6) == was == filtering.settings_of({"filtering": rev6})
    assert filtering.settings_from(rev6) != FilterParams()  # such a reference is refused
    assert FilterParams().revision == 7 and FilterParams().hold_tv > 0
    with pytest.raises(ValueError, match="hold_tv"):
        FilterParams(hold_tv=-1.0)
