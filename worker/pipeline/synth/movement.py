"""The healthy movement model: one BBT cycle as keyframed joint-angle curves, per-subject
variation, and sampling the curves at 22 fps. SYNTHETIC DATA.

A cycle is reach–grasp–transport–release. Eight driving channels (``CHANNELS``: trunk forward
and lateral lean, shoulder elevation and plane, elbow, wrist flexion in degrees; pinch and curl
grips 0 = open .. 1 = closed) are keyframed at ``PHASES`` and joined by a monotone cubic; the
grips blend each of the 14 finger angles between the subject's open and closed hand.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from worker.pipeline.pose.base import Hand

FPS = 22.0

# Keyframe phases of one cycle and the healthy value of each channel there (degrees; grips
# 0 = open .. 1 = closed). Phases: start above the near compartment, reach into it, grasp,
# lift, over the partition, release, return.
PHASES = np.array([0.0, 0.2, 0.32, 0.5, 0.66, 0.78])
CHANNELS = ("trunk", "lean", "shoulder", "plane", "elbow", "wrist", "pinch", "curl")
# Column of each channel in a (T, 8) or (K, 8) channel array, e.g. ``drive[:, CHANNEL["elbow"]]``.
CHANNEL = {name: i for i, name in enumerate(CHANNELS)}
HEALTHY_KEYS = np.array(
    [
        [7.0, 10.0, 11.0, 9.0, 10.0, 8.0],  # trunk forward lean
        [0.0, 1.0, 1.5, 0.5, -1.0, 0.0],  # lateral lean
        [28.0, 38.0, 36.0, 48.0, 42.0, 33.0],  # shoulder elevation
        [15.0, 18.0, 18.0, 2.0, -18.0, -5.0],  # shoulder plane (+ outward, − across body)
        [88.0, 45.0, 50.0, 72.0, 58.0, 80.0],  # elbow flexion
        [18.0, 24.0, 30.0, 20.0, 26.0, 18.0],  # wrist flexion
        [0.35, 0.0, 1.0, 1.0, 0.05, 0.35],  # pinch grip (index, thumb)
        [0.45, 0.15, 0.9, 0.9, 0.2, 0.45],  # curl (middle, ring, little)
    ]
).T  # (K phases, channels)
# 14 finger angles (FINGER_ANGLES order) open and closed, degrees.
FINGER_OPEN = np.array([5, 10, 5, 8, 12, 6, 12, 18, 8, 15, 20, 10, 10, 5], dtype=float)
FINGER_CLOSED = np.array([45, 55, 25, 50, 62, 30, 58, 72, 36, 62, 78, 42, 30, 28], dtype=float)
# Which grip drives each finger angle: 1 = pinch, 0 = curl (middle mixes both).
PINCH_WEIGHT = np.array([1, 1, 1, 0.5, 0.5, 0.5, 0, 0, 0, 0, 0, 0, 1, 1], dtype=float)


@dataclass(frozen=True)
class Subject:
    """A synthetic person: body size, posture style and tempo (per-subject variation).

    Attributes:
        subject_id: differs across seeds ("synth-<seed>-<index>").
        scale: body size factor; hand_scale: hand size factor.
        key_offset: (K, channels) added to HEALTHY_KEYS.
        key_gain: (channels,) amplitude factor about each channel's cycle mean.
        finger_open, finger_closed: (14,) degrees.
        period_s: seconds per block (healthy ≈ 0.8-1.2 s: 50-75 blocks a minute).
        hand: tested hand.
    """

    subject_id: str
    scale: float
    hand_scale: float
    key_offset: np.ndarray
    key_gain: np.ndarray
    finger_open: np.ndarray
    finger_closed: np.ndarray
    period_s: float
    hand: Hand


def make_subject(seed: int, index: int) -> Subject:
    """The ``index``-th synthetic subject of ``seed`` (deterministic)."""
    rng = np.random.default_rng([seed, index, 1])
    sd = np.array([3.0, 1.0, 5.0, 6.0, 7.0, 5.0, 0.06, 0.06])
    # A posture offset per channel, plus a per-phase shape; a healthy population, so ±2 SD.
    offset = np.clip(rng.normal(0.0, 1.0, len(CHANNELS)), -2.0, 2.0) * sd
    shaped = offset + rng.normal(0.0, 0.35, (len(PHASES), len(CHANNELS))) * sd
    style = rng.normal(0.0, 2.5, 14)
    return Subject(
        subject_id=f"synth-{seed}-{index:03d}",
        scale=float(rng.uniform(0.9, 1.1)),
        hand_scale=float(rng.uniform(0.9, 1.1)),
        key_offset=shaped,
        key_gain=rng.uniform(0.85, 1.15, len(CHANNELS)),
        finger_open=np.clip(FINGER_OPEN + style + rng.normal(0.0, 1.5, 14), 0.0, None),
        finger_closed=FINGER_CLOSED + style + rng.normal(0.0, 2.5, 14),
        period_s=float(rng.uniform(0.8, 1.2)),
        hand="left" if rng.random() < 0.15 else "right",
    )


@dataclass
class MovementPlan:
    """One subject's movement under one condition; a condition edits it in place.

    Attributes:
        keys: (K, 8) keyframe values, PHASES × CHANNELS, degrees (grips 0..1).
        finger_open, finger_closed: (14,) finger flexion with the hand open / closed, degrees.
        period_s: seconds per cycle; hold_s: pause before the grasp and the release, seconds.
        jerk_deg: amplitude (degrees) of 2-6 Hz submovements added to the arm channels while
            the hand moves (jerky movement; 0 = smooth).
        fail_rate: fraction of attempts whose grasp fails: the hand closes, lifts a little and
            opens again over the start compartment (the block drops), then tries again.
    """

    keys: np.ndarray
    finger_open: np.ndarray
    finger_closed: np.ndarray
    period_s: float
    hold_s: float = 0.0
    jerk_deg: float = 0.0
    fail_rate: float = 0.0


@dataclass(frozen=True)
class CycleKnots:
    """When one generated attempt passed its keyframes (the truth behind ``bbt synth``).

    Attributes:
        times_s: (K,) seconds of the PHASES keyframes (after any hold): 0 start above the near
            compartment, 1 the hand starts closing, 2 closed on the block, 3 starts opening,
            4 fully open over the far compartment, 5 on the way back. A failed attempt has
            keyframes 0-4 only, all over the near compartment.
        failed: the grasp failed (no block crossed the partition).
    """

    times_s: tuple[float, ...]
    failed: bool = False


def healthy_plan(subject: Subject) -> MovementPlan:
    """The subject's own healthy movement: HEALTHY_KEYS with their offsets and gains."""
    base = HEALTHY_KEYS + subject.key_offset
    mean = base.mean(axis=0)
    keys = mean + (base - mean) * subject.key_gain
    return MovementPlan(
        keys, subject.finger_open.copy(), subject.finger_closed.copy(), subject.period_s
    )


def _failed_keys(keys: np.ndarray) -> np.ndarray:
    """Keyframes 0-4 of a failed attempt: the hand closes on the block, lifts it a little
    where it is and opens again (the block drops back), without moving across."""
    fail = keys[:5].copy()
    fail[3] = keys[2]
    fail[3, CHANNEL["shoulder"]] += 4.0  # a small lift
    fail[4] = fail[3]
    for grip in ("pinch", "curl"):
        fail[4, CHANNEL[grip]] = keys[4, CHANNEL[grip]]  # opens: the block drops
    return fail


def _submovements(times: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(T, 4) unit-amplitude 2-6 Hz wobble for shoulder, plane, elbow and wrist: the
    corrective submovements of a jerky, poorly coordinated movement."""
    out = np.zeros((len(times), 4))
    for k in range(4):
        for _ in range(3):
            f, phase = rng.uniform(2.0, 6.0), rng.uniform(0.0, 2 * np.pi)
            out[:, k] += np.sin(2 * np.pi * f * times + phase) / 3.0
    return out


def drive_angles(
    plan: MovementPlan, duration_s: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[CycleKnots]]:
    """Sample the keyframed cycle at 22 fps, with per-cycle tempo and keyframe jitter.

    Args:
        plan: the movement; duration_s: seconds; rng: the recording's generator.

    Returns:
        times (T,) s, channels (T, 8) in CHANNELS order, finger (T, 14) degrees, and the
        keyframe times of every attempt (``CycleKnots``, including those cut by the ends).
    """
    from scipy.interpolate import PchipInterpolator

    n = max(round(duration_s * FPS), 2)
    times = np.arange(n) / FPS
    knots_t: list[float] = []
    knots_v: list[np.ndarray] = []
    cycles: list[CycleKnots] = []
    t = -rng.uniform(0.0, plan.period_s)  # start anywhere in a cycle
    jitter_sd = np.array([1.5, 0.5, 2.5, 3.0, 3.0, 2.5, 0.04, 0.04])
    # Failed grasps draw from their own generator, so the other attempts stay as they were.
    fail_rng = np.random.default_rng(rng.integers(2**32)) if plan.fail_rate else None
    while t < duration_s + plan.period_s:
        period = plan.period_s * rng.uniform(0.9, 1.1)
        keys = plan.keys + rng.normal(0.0, 1.0, plan.keys.shape) * jitter_sd
        failed = fail_rng is not None and fail_rng.random() < plan.fail_rate
        if failed:
            keys = _failed_keys(keys)
        extra = 0.0
        cycle_t: list[float] = []
        for j, ph in enumerate(PHASES[: len(keys)]):
            knots_t.append(t + ph * period + extra)
            knots_v.append(keys[j])
            if j != 1:
                cycle_t.append(knots_t[-1])  # fully open (4) is before the hold after it
            if plan.hold_s and j in (1, 4):  # hesitate before grasping and before releasing
                extra += plan.hold_s
                knots_t.append(t + ph * period + extra)
                knots_v.append(keys[j])
            if j == 1:
                cycle_t.append(knots_t[-1])  # the hand starts closing after the hold
        cycles.append(CycleKnots(tuple(cycle_t), failed))
        # A failed attempt is over once the hand has opened: the next one starts sooner.
        t += (PHASES[4] + 0.1 if failed else 1.0) * period + extra
    channels = PchipInterpolator(np.array(knots_t), np.array(knots_v), axis=0)(times)
    if plan.jerk_deg:
        arm = [CHANNEL[c] for c in ("shoulder", "plane", "elbow", "wrist")]
        channels[:, arm] += plan.jerk_deg * _submovements(times, rng)
    pinch = np.clip(channels[:, CHANNEL["pinch"]], 0.0, 1.0)[:, None]
    curl = np.clip(channels[:, CHANNEL["curl"]], 0.0, 1.0)[:, None]
    grip = PINCH_WEIGHT * pinch + (1.0 - PINCH_WEIGHT) * curl
    finger = plan.finger_open + grip * (plan.finger_closed - plan.finger_open)
    finger = np.clip(finger + rng.normal(0.0, 0.5, finger.shape), 0.0, 160.0)
    return times, channels, finger, cycles
