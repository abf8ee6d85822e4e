"""Temporal filtering and depth checks: known signals in, known answers out."""

from __future__ import annotations

import numpy as np
import pytest

from tests.skeletons import build_frame, random_angles
from worker.pipeline import filtering
from worker.pipeline import filtering_checks as checks
from worker.pipeline import filtering_modes as modes
from worker.pipeline.filtering import UNFILTERED, FilterParams
from worker.pipeline.kinematics import ANGLE_NAMES, KinematicsParams, compute_angles
from worker.pipeline.pose.base import PoseSequence

FS = 22.0
INDEX_PIP = ANGLE_NAMES.index("index_pip")
# Real resting hands' 2D jitter per joint and axis, in this camera's px (1 mm): their 2D bone
# lengths' SD / √2, in palm lengths × 90 mm, median over the bench's TUNED still stretches
# (0.44-1.14; 0.45 on a 1080p frame; bench_filtering.image_jitter).
IMAGE_NOISE_PX = 0.55


def hand_sequence(
    frames: list[dict[str, float]],
    depth_noise_m: float = 0.0,
    seed: int = 0,
    body_noise_m=0.0,
    image_noise_px: float = 0.0,
):
    """A PoseSequence of known angles seen by an orthographic camera (1 mm = 1 px), with noise
    added to the hand's depth, optionally to its 2D image keypoints (each axis of each joint,
    px; ``IMAGE_NOISE_PX`` is the real resting hands') and to every body coordinate."""
    bodies, hands = zip(*(build_frame(a) for a in frames), strict=True)
    body, hand = np.stack(bodies), np.stack(hands)
    T = len(frames)
    rng = np.random.default_rng(seed)
    noisy = hand.copy()
    noisy[:, 1:, 2] += rng.normal(0.0, depth_noise_m, (T, 20))
    body = body + rng.normal(0.0, body_noise_m, body.shape)
    # Drawn last, so a seed's other noise is the same with or without it.
    image = hand[..., :2] * 1000.0 + 500.0
    if image_noise_px:
        image = image + rng.normal(0.0, image_noise_px, image.shape)
    noisy[:, 0] = body[:, 5]  # the hand's wrist on the body's (right) wrist
    body_image = body[..., :2] * 1000.0 + 500.0
    return PoseSequence(np.arange(T) / FS, body, body_image, np.ones((T, 8)), noisy, image,
                        np.ones(T), ("",) * T, "right", "synthetic", (1920, 1080))  # fmt: skip


def test_hand_sequence_image_noise_is_the_asked_and_leaves_the_rest() -> None:
    frames = [dict(random_angles(np.random.default_rng(4)))] * 200
    exact = hand_sequence(frames, 0.001, seed=3, body_noise_m=0.002)
    seen = hand_sequence(frames, 0.001, seed=3, body_noise_m=0.002, image_noise_px=0.5)
    np.testing.assert_array_equal(seen.hand_world, exact.hand_world)  # same depth noise
    np.testing.assert_array_equal(seen.body_world, exact.body_world)
    assert np.std(seen.hand_image - exact.hand_image) == pytest.approx(0.5, rel=0.05)


def test_segments_bridge_short_gaps_only() -> None:
    ok = np.array([1, 1, 0, 1, 0, 0, 0, 1], bool)
    assert filtering.segments(ok, 1) == [(0, 4), (7, 8)]
    assert filtering.segments(ok, 3) == [(0, 8)]
    assert filtering.segments(np.zeros(4, bool), 3) == []


def test_hampel_replaces_a_spike_and_leaves_a_smooth_signal() -> None:
    t = np.arange(60) / FS
    x = np.stack([np.sin(2 * np.pi * t), np.cos(2 * np.pi * t), 0 * t], axis=1)
    spiked = x.copy()
    spiked[30] += [0.0, 0.0, 5.0]  # a jump no hand makes in 1/22 s
    out = filtering.hampel(spiked, 7, 3.0)
    np.testing.assert_allclose(out[30], np.median(x[27:34], axis=0), atol=1e-12)
    assert np.abs(out[30] - x[30]).max() < 0.05
    np.testing.assert_array_equal(np.delete(out, 30, 0), np.delete(x, 30, 0))


def test_lowpass_keeps_movement_and_removes_jitter() -> None:
    t = np.arange(220) / FS
    slow, fast = np.sin(2 * np.pi * 1.0 * t), np.sin(2 * np.pi * 9.0 * t)
    out = filtering.lowpass(np.stack([slow, fast], 1), FS, 6.0, 4)
    inner = slice(30, -30)
    assert np.ptp(out[inner, 0]) == pytest.approx(np.ptp(slow[inner]), rel=0.01)
    assert np.abs(out[inner, 1]).max() < 0.1  # 9 Hz, above the 6 Hz cutoff


def test_missing_frames_stay_missing_and_long_gaps_are_not_filtered_across() -> None:
    x = np.r_[np.zeros(30), np.ones(30)][:, None].repeat(3, 1)
    ok = np.ones(60, bool)
    ok[27:33] = False  # 6 frames: more than max_gap, so two separate tracks
    ok[10:12] = False  # 2 frames: bridged for the filter, NaN in the output
    out = filtering.smooth(x, ok, FS, FilterParams())
    assert np.isnan(out[~ok]).all() and np.isfinite(out[ok]).all()
    # Neither side of the lost track leaks into the other.
    np.testing.assert_allclose(out[:27][ok[:27]], 0.0, atol=1e-9)
    np.testing.assert_allclose(out[33:], 1.0, atol=1e-9)


def test_resting_hand_with_depth_noise_reads_steady() -> None:
    rest = dict(random_angles(np.random.default_rng(4)))
    # 1 mm of depth noise: about the raw scatter of real resting MediaPipe hands (~3-5°).
    seq = hand_sequence([rest] * 88, depth_noise_m=0.001, seed=1)
    raw = compute_angles(seq, 0.0, params=KinematicsParams(filtering=UNFILTERED))
    got = compute_angles(seq, 0.0)
    raw_sd, sd = np.nanstd(raw.values[:, :14], axis=0), np.nanstd(got.values[:, :14], axis=0)
    assert raw_sd.max() > 4.0  # the noise is real...
    assert (sd <= 0.5 * raw_sd).all() and sd.max() < 2.5  # ...and the still 2D hand removes it
    assert np.median(np.abs(np.diff(got.values[:, :14], axis=0))) < 0.1
    noise = got.filtering["noise_deg"]
    assert set(noise) == set(ANGLE_NAMES)
    assert noise["index_dip"] == pytest.approx(raw_sd[2], rel=0.4)
    assert noise["elbow"] < 0.1  # the arm had no noise


def _closing(T: int, start: int, duration_s: float, lo: float, hi: float) -> np.ndarray:
    """Angle going lo -> hi with a raised-cosine profile over duration_s, from frame start."""
    t = (np.arange(T) - start) / FS
    u = np.clip(t / duration_s, 0.0, 1.0)
    return lo + (hi - lo) * 0.5 * (1 - np.cos(np.pi * u))


@pytest.mark.parametrize(("start", "duration_s", "lo", "hi"), [(30, 0.2, 10.0, 60.0),
                                                             (20, 1.0, 10.0, 40.0),
                                                             (20, 2.0, 10.0, 40.0)])  # fmt: skip
def test_finger_movement_keeps_its_range_and_peak_speed(
    start: int, duration_s: float, lo: float, hi: float
) -> None:
    # A 0.2 s grasp (BBT speed) and slow 1-2 s flexions, which move little in this camera's
    # 2D (the finger curls towards it), so the stillness gate must not take them for rest.
    T = 88
    base = dict(random_angles(np.random.default_rng(5)))
    pip = _closing(T, start, duration_s, lo, hi)
    frames = [dict(base, index_pip=float(p)) for p in pip]
    got = compute_angles(hand_sequence(frames), 0.0).values[:, INDEX_PIP]
    assert np.ptp(got) == pytest.approx(np.ptp(pip), rel=0.10)
    peak = np.abs(np.diff(pip)).max() * FS
    assert np.abs(np.diff(got)).max() * FS == pytest.approx(peak, rel=0.10)


def test_interpolated_frames_are_not_measured() -> None:
    rest = random_angles(np.random.default_rng(6))
    seq = hand_sequence([rest] * 30)
    notes = list(seq.notes)
    notes[12] = "hand interpolated through occlusion"
    seq = PoseSequence(**{**seq.__dict__, "notes": tuple(notes)})
    got = compute_angles(seq, 0.0)
    assert not got.valid[12] and np.isnan(got.values[12]).all()
    assert got.valid[[11, 13]].all()
    assert got.filtering["not_measured_frames"] == 1


def test_a_finger_whose_3d_contradicts_the_2d_is_not_scored() -> None:
    seq = hand_sequence([random_angles(np.random.default_rng(7))] * 30)
    # Frame 5: the index finger's 3D model points its distal bones the other way in x, y.
    seq.hand_world[5, 6:9, :2] = 2 * seq.hand_world[5, 5, :2] - seq.hand_world[5, 6:9, :2]
    doubts = filtering.depth_doubts(seq.hand_world, seq.hand_image, FilterParams())
    assert doubts[5, list(filtering.FINGER_JOINTS).index("index")]
    assert doubts.sum() == 1
    got = compute_angles(seq, 0.0)
    assert not got.valid[5] and np.isnan(got.values[5, :3]).all()
    assert np.isfinite(got.values[5, 3:]).all()  # the other fingers are kept
    assert got.filtering["doubtful_frames"] == 1


def test_noise_figure_is_the_robust_sd_of_the_residual() -> None:
    rng = np.random.default_rng(8)
    raw = rng.normal(0.0, [1.0, 3.0], (4000, 2))
    out = filtering.noise_deg(raw, np.zeros((4000, 2)), ("a", "b"))
    assert out["a"] == pytest.approx(1.0, rel=0.05) and out["b"] == pytest.approx(3.0, rel=0.05)


def test_settings_round_trip_and_old_summaries_read_as_unfiltered() -> None:
    p = FilterParams(cutoff_hz=5.0)
    assert filtering.settings_from({**p.as_dict(), "noise_deg": {}}) == p
    assert filtering.settings_of({"angles": {}}) == UNFILTERED
    assert filtering.settings_of({"filtering": p.as_dict()}) == p
    for bad in ({"method": "kalman"}, {"still_cutoff_hz": 8.0}):
        with pytest.raises(ValueError):
            FilterParams(**bad)


def _flipped(seq: PoseSequence, frames: slice, angles: dict[str, float]) -> PoseSequence:
    """``seq`` whose 3D hand (not its 2D image) shows ``angles`` on ``frames``: a depth mode."""
    world = seq.hand_world.copy()
    true = np.median(world[:, 1:], axis=0)  # the resting hand (its depth noise has median 0)
    world[frames, 1:] += build_frame(angles)[1][1:] - true  # the same noise, other shape
    return PoseSequence(**{**seq.__dict__, "hand_world": world})


def test_a_depth_mode_on_a_still_finger_is_replaced_by_the_dominant_one() -> None:
    # A resting hand whose 3D index PIP sits 45° away for 20 frames (0.9 s, far longer than
    # the Hampel window) while its 2D image never moves: the filtered angle stays at the truth.
    rest = dict(random_angles(np.random.default_rng(9)), index_pip=30.0)
    seq = hand_sequence([rest] * 88, depth_noise_m=0.0005, seed=3)
    seq = _flipped(seq, slice(40, 60), dict(rest, index_pip=75.0))
    raw = compute_angles(seq, 0.0, params=KinematicsParams(filtering=UNFILTERED))
    assert np.nanmedian(raw.values[40:60, INDEX_PIP]) > 70.0  # the mode is in the input...
    without = FilterParams(mode_check=False)
    old = compute_angles(seq, 0.0, params=KinematicsParams(filtering=without))
    assert np.nanmax(old.values[:, INDEX_PIP]) > 40.0  # ...and the low-pass alone smears it
    got = compute_angles(seq, 0.0).values[:, INDEX_PIP]
    assert np.isfinite(got).all()
    np.testing.assert_allclose(got, 30.0, atol=2.5)
    assert np.nanstd(got) < 1.0


def test_a_real_closing_finger_with_the_same_jump_is_kept() -> None:
    # The same 45° change for 20 frames, but the finger really closes (its 2D moves too).
    rest = dict(random_angles(np.random.default_rng(9)), index_pip=30.0)
    pip = _closing(88, 38, 0.2, 30.0, 75.0) - _closing(88, 60, 0.2, 0.0, 45.0)
    seq = hand_sequence([dict(rest, index_pip=float(p)) for p in pip], 0.0005, seed=3)
    got = compute_angles(seq, 0.0).values[:, INDEX_PIP]
    np.testing.assert_allclose(np.nanmedian(got[45:58]), 75.0, atol=2.0)
    assert np.ptp(got) == pytest.approx(45.0, rel=0.10)


def test_a_mode_is_only_replaced_where_the_2d_did_not_move() -> None:
    # reject_modes alone: 3D jumps on frames 20-29 of a still stretch; on frames 20-24 the
    # 2D moved as much as the 3D (kept), on 25-29 it did not (replaced by the dominant shape).
    T = 50
    x = np.zeros((T, 3))
    x[:, 0] = 0.05 + 1e-4 * np.sin(np.arange(T))  # tiny noise: the steps' scale
    img = x[:, :2] * 1000.0
    x[20:30, 2] += 0.02  # 20 mm in depth
    img[20:25, 1] += 20.0  # ...seen in 2D on the first five
    out = modes.reject_modes(x, img, np.ones(T, bool), 0.08, 80.0, 4.0, 0.05, 0.25, 9)
    np.testing.assert_array_equal(out[20:25], x[20:25])
    np.testing.assert_allclose(out[25:30, 2], 0.0, atol=1e-12)
    np.testing.assert_array_equal(np.delete(out, np.s_[20:30], 0), np.delete(x, np.s_[20:30], 0))
    assert (modes.reject_modes(x, img, np.zeros(T, bool), 0.08, 80.0, 4, 0.05, 0.25, 9) == x).all()


def test_a_first_sample_outlier_is_rejected_and_a_finger_is_replaced_whole() -> None:
    x = np.zeros((20, 6))
    x[:, 3] = 0.01 * np.arange(20)  # a second point moving steadily
    x[0, :3] = [0.0, 0.0, 5.0]  # the first point of the first frame is off
    out = filtering.hampel(x, 7, 3.0)
    # Edge-repeated padding would fill frame 0's window with itself and keep it; mirrored, it
    # is replaced, and so is its row's other point (by its mirrored window's median, 0.02).
    np.testing.assert_allclose(out[0], [0.0, 0.0, 0.0, 0.02, 0.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(out[1:], x[1:])


def test_short_holes_in_a_still_stretch_are_closed_and_long_ones_kept() -> None:
    m = np.array([0, 1, 1, 0, 0, 1, 0, 0, 0, 1, 0], bool)
    got = modes.close_holes(m, 2)
    np.testing.assert_array_equal(got, [0, 1, 1, 1, 1, 1, 0, 0, 0, 1, 0])


def test_a_still_stretch_is_not_pinned_to_its_noisy_first_sample() -> None:
    x = np.full((60, 1), 2.0)
    x[0] = 10.0  # one bad sample at the track's start
    own_end = modes.still_lowpass(x, FS, 0.5, True, True, 9)
    # Spread like any spike (8 × ~2·0.5/22 ≈ 0.4 at most), not held at 10 as odd padding does.
    assert np.abs(own_end - 2.0).max() < 0.5
    joined = modes.still_lowpass(x, FS, 0.5, False, True, 9)  # a join: meets the sample there
    assert joined[0, 0] == pytest.approx(10.0, abs=0.5)


def test_settings_stored_before_the_mode_check_read_as_without_it() -> None:
    settle_keys = ("settle_check", "settle_tolerance", "settle_frames", "settle_window")
    new_keys = ("revision", "still_bridge", "mode_check", "mode_sigmas", "mode_floor", "mode_ratio")
    old = {k: v for k, v in FilterParams().as_dict().items() if k not in new_keys + settle_keys}
    was = FilterParams(revision=1, mode_check=False, still_bridge=0, settle_check=False)
    assert filtering.settings_from(old) == was == filtering.settings_of({"filtering": old})
    assert filtering.settings_from(old) != FilterParams()  # such a reference is refused
    new = FilterParams(mode_sigmas=5.0, still_bridge=1, settle_frames=3)
    assert filtering.settings_from(new.as_dict()) == new
    # Revision 2 (the mode check, no track-start check) reads as such, and is refused too.
    rev2 = {**old, "revision": 2, "mode_check": True, "still_bridge": 2}
    assert filtering.settings_from(rev2) == FilterParams(revision=2, settle_check=False)
    assert filtering.settings_from(rev2) != FilterParams()


LITTLE_PIP = ANGLE_NAMES.index("little_pip")


def _settling_hand(restart: int | None = None) -> tuple[PoseSequence, dict[str, float]]:
    """A resting hand (little PIP 30°) whose track starts with MediaPipe's fit converging: the
    little finger's 2D and 3D shown at 75, 66, 57, 48, 39° on its first 5 frames, then at rest;
    optionally the track is lost for 5 frames at ``restart`` and settles the same way again."""
    rest = dict(random_angles(np.random.default_rng(12)), little_pip=30.0)
    pip = np.full(88, 30.0)
    for s in [0] if restart is None else [0, restart + 5]:
        pip[s : s + 5] = [75.0, 66.0, 57.0, 48.0, 39.0]
    seq = hand_sequence([dict(rest, little_pip=float(p)) for p in pip], 0.0005, seed=4)
    if restart is not None:
        lost = slice(restart, restart + 5)
        seq.hand_world[lost], seq.hand_image[lost], seq.hand_score[lost] = np.nan, np.nan, 0.0
    return seq, rest


@pytest.mark.parametrize("restart", [None, 40])
def test_a_track_start_still_settling_takes_its_settled_shape(restart: int | None) -> None:
    seq, _ = _settling_hand(restart)
    off = KinematicsParams(filtering=FilterParams(settle_check=False))
    before = compute_angles(seq, 0.0, params=off)
    assert before.values[0, LITTLE_PIP] > 50.0  # without the check the settling is read
    got = compute_angles(seq, 0.0)
    frames = got.valid if restart is None else np.r_[0:restart, restart + 5 : 88]
    np.testing.assert_allclose(got.values[frames, LITTLE_PIP], 30.0, atol=2.0)
    # Only fingers whose fit converged are touched, and no frame is lost for it.
    np.testing.assert_allclose(got.values[:, :9], before.values[:, :9], atol=1e-9, equal_nan=True)
    np.testing.assert_array_equal(got.valid, before.valid)
    assert got.valid.sum() == 88 - (0 if restart is None else 5)


def test_settling_is_only_looked_for_at_a_track_start() -> None:
    image = np.zeros((30, 21, 2))
    image[:, 9] = [0.0, 100.0]  # palm length 100 px
    image[:, 20] = [50.0, 200.0]
    image[:3, 20] += 30.0  # frames 0-2: 0.42 palm lengths away from where the finger stays
    image[15:18, 20] += 30.0  # the same in the middle of the track: a movement, never settling
    ok = np.ones(30, bool)
    little = filtering.FINGER_JOINTS["little"]
    got = checks.settling(image, ok, little, 0.05, 5, 9)
    np.testing.assert_array_equal(np.flatnonzero(got), [0, 1, 2])
    assert not checks.settling(image, ok, little, 0.05, 2, 9)[2]  # at most `longest` frames
    ok[15] = False  # the track restarts at 16: its first frames, 16-17, are settling
    got2 = checks.settling(image, ok, little, 0.05, 5, 9)
    assert np.flatnonzero(got2).tolist() == [0, 1, 2, 16, 17]
    # Held only where the finger is still once settled.
    still = np.ones(30, bool)
    np.testing.assert_array_equal(checks.still_after(got, still), got)
    still[3] = False
    assert not checks.still_after(got, still).any()
    y = np.arange(30.0)[:, None]
    np.testing.assert_array_equal(checks.hold_back(y, got)[:4, 0], [3.0, 3.0, 3.0, 3.0])


THUMB_IP, THUMB_TIP = filtering.FINGER_JOINTS["thumb"][-2:]


@pytest.mark.parametrize(("jump", "turn"), [(2.0, 1.0), (1.0, 1.0), (1.0, 0.3)])
def test_a_thumb_tip_bone_is_doubtful_where_its_3d_length_jumps_alone(jump, turn) -> None:
    # ±30 % 3D noise on the tip bone (IP to tip); frames 10-15: its 3D length doubled (the
    # image unchanged), or both foreshortened to 0.3 by a turn (MediaPipe's 3D follows).
    f3, f2 = 1.0 + np.random.default_rng(3).uniform(-0.3, 0.3, 30), np.ones(30)
    f3[10:16], f2[10:16] = (jump if jump > 1 else turn * f3[10:16]), turn
    seq = hand_sequence([random_angles(np.random.default_rng(7))] * 30)
    for a, f in ((seq.hand_world, f3), (seq.hand_image, f2)):
        a[:, THUMB_TIP] = a[:, THUMB_IP] + f[:, None] * (a[:, THUMB_TIP] - a[:, THUMB_IP])
    doubts = filtering.depth_doubts(seq.hand_world, seq.hand_image, FilterParams())
    assert np.flatnonzero(doubts[:, 0]).tolist() == (list(range(10, 16)) if jump > 1 else [])
    assert not doubts[:, 1:].any()
    old = filtering.depth_doubts(seq.hand_world, seq.hand_image, FilterParams(depth_2d=False))
    assert old[10:16, 0].all() == (jump > 1 or turn < 1)  # revision 4 took the turn for a jump


def _scaled_hand(scale: np.ndarray, x_px: np.ndarray | float = 0.0, seed: int = 12) -> PoseSequence:
    """A resting hand whose 2D image is scaled about its wrist by ``scale`` (T,) per frame (its
    3D unchanged), shifted right by ``x_px`` (T,) px, with 0.3 px 2D noise."""
    seq = hand_sequence([random_angles(np.random.default_rng(9))] * len(scale))
    img, wrist = seq.hand_image, seq.hand_image[:, :1]
    shift = np.broadcast_to(x_px, scale.shape)[:, None, None] * np.array([1.0, 0.0])
    noise = np.random.default_rng(seed).normal(0.0, 0.3, img.shape)
    image = wrist + scale[:, None, None] * (img - wrist) + shift + noise
    return PoseSequence(**{**seq.__dict__, "hand_image": image})


def test_a_palm_doubling_for_ten_frames_on_a_still_hand_is_a_wrong_fit() -> None:
    scale = np.ones(66)
    scale[20:30] = 2.0  # another fit of the whole hand, the wrist where it was
    seq = _scaled_hand(scale)
    wrong = filtering.wrong_fit(seq.hand_image, np.ones(66, bool), FilterParams())
    assert np.flatnonzero(wrong).tolist() == list(range(20, 30))
    doubts = filtering.depth_doubts(seq.hand_world, seq.hand_image, FilterParams())
    assert doubts[20:30].all() and not doubts[:20].any() and not doubts[30:].any()
    ok = np.arange(66) != 19  # a frame under the hand-score threshold: the same tracks in both
    got = filtering.depth_doubts(seq.hand_world, seq.hand_image, FilterParams(), ok).any(axis=1)
    assert (got == filtering.wrong_fit(seq.hand_image, ok, FilterParams())).all()
    got = compute_angles(seq, 0.0)
    assert not got.valid[20:30].any() and got.valid[:20].all() and got.valid[30:].all()
    off = FilterParams(fit_check=False)  # revision 3: nothing marked
    assert not filtering.wrong_fit(seq.hand_image, np.ones(66, bool), off).any()


# Every other frame for 10 frames: the track's own fit stays the majority. At the track start:
# frame 0 the palm detector's rough fit, then a wrong one, then right: it takes frame 0 along.
@pytest.mark.parametrize(("at", "k", "wrong"), [(np.s_[21:41:2], 1.4, range(21, 41, 2)),
                                                (np.s_[1:19], 1.7, range(19))])  # fmt: skip
def test_two_fits_keep_the_one_the_track_holds(at: slice, k: float, wrong: range) -> None:
    scales = np.ones(66)
    scales[at] = k
    got = filtering.wrong_fit(_scaled_hand(scales).hand_image, np.ones(66, bool), FilterParams())
    assert np.flatnonzero(got).tolist() == list(wrong)


@pytest.mark.parametrize("seconds", [0.3, 1.0, 2.0])
def test_a_hand_smoothly_approaching_the_camera_is_never_doubtful(seconds: float) -> None:
    # Pure depth movement: the wrist stays put in 2D, the palm grows 1 -> 2 -> 1 smoothly.
    t = np.arange(88) / FS
    rise = np.clip((t - 1.0) / seconds, 0, 1) - np.clip((t - 1.0 - 1.5 * seconds) / seconds, 0, 1)
    seq = _scaled_hand(1.0 + 0.5 * (1 - np.cos(np.pi * rise)))
    assert not filtering.wrong_fit(seq.hand_image, np.ones(88, bool), FilterParams()).any()
    assert compute_angles(seq, 0.0).valid.all()


@pytest.mark.parametrize("back", [True, False])
def test_a_quick_turn_of_a_moving_hand_is_kept(back: bool) -> None:
    # The palm halves in 3 frames (a turn) while the hand moves 40 px a frame (~0.5 palm),
    # rests 10 frames, turns back while moving on, or back through where it turned.
    scale = np.interp(np.arange(66), [0, 20, 23, 33, 36, 65], [1, 1, 0.5, 0.5, 1, 1])
    speed = np.zeros(66)
    speed[18:23], speed[35:40] = 40.0, -40.0 if back else 40.0
    seq = _scaled_hand(scale, np.cumsum(speed))
    assert not filtering.wrong_fit(seq.hand_image, np.ones(66, bool), FilterParams()).any()


def test_settings_stored_before_the_fit_check_read_as_without_it() -> None:
    fit_keys = ("fit_check", "fit_window", "fit_tol", "fit_jump", "fit_still")
    rev3 = {k: v for k, v in FilterParams(revision=3).as_dict().items() if k not in fit_keys}
    was = FilterParams(revision=3, fit_check=False)
    assert filtering.settings_from(rev3) == was == filtering.settings_of({"filtering": rev3})
    assert filtering.settings_from(rev3) != FilterParams()  # such a reference is refused
    new = FilterParams(fit_tol=0.2)
    assert filtering.settings_from({**new.as_dict(), "noise_deg": {}}) == new
    assert FilterParams().revision >= 6 and FilterParams().fit_check
    rev4 = {k: v for k, v in FilterParams(revision=4).as_dict().items() if k != "depth_2d"}
    assert filtering.settings_from(rev4) == FilterParams(revision=4, depth_2d=False)
