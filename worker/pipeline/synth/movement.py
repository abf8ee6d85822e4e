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
    """

    keys: np.ndarray
    finger_open: np.ndarray
    finger_closed: np.ndarray
    period_s: float
    hold_s: float = 0.0


def healthy_plan(subject: Subject) -> MovementPlan:
    """The subject's own healthy movement: HEALTHY_KEYS with their offsets and gains."""
    base = HEALTHY_KEYS + subject.key_offset
    mean = base.mean(axis=0)
    keys = mean + (base - mean) * subject.key_gain
    return MovementPlan(
        keys, subject.finger_open.copy(), subject.finger_closed.copy(), subject.period_s
    )


def drive_angles(
    plan: MovementPlan, duration_s: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample the keyframed cycle at 22 fps, with per-cycle tempo and keyframe jitter.

    Args:
        plan: the movement; duration_s: seconds; rng: the recording's generator.

    Returns:
        times (T,) s, channels (T, 8) in CHANNELS order, finger (T, 14) degrees.
    """
    from scipy.interpolate import PchipInterpolator

    n = max(round(duration_s * FPS), 2)
    times = np.arange(n) / FPS
    knots_t: list[float] = []
    knots_v: list[np.ndarray] = []
    t = -rng.uniform(0.0, plan.period_s)  # start anywhere in a cycle
    jitter_sd = np.array([1.5, 0.5, 2.5, 3.0, 3.0, 2.5, 0.04, 0.04])
    while t < duration_s + plan.period_s:
        period = plan.period_s * rng.uniform(0.9, 1.1)
        keys = plan.keys + rng.normal(0.0, 1.0, plan.keys.shape) * jitter_sd
        extra = 0.0
        for j, ph in enumerate(PHASES):
            knots_t.append(t + ph * period + extra)
            knots_v.append(keys[j])
            if plan.hold_s and j in (1, 4):  # hesitate before grasping and before releasing
                extra += plan.hold_s
                knots_t.append(t + ph * period + extra)
                knots_v.append(keys[j])
        t += period + extra
    channels = PchipInterpolator(np.array(knots_t), np.array(knots_v), axis=0)(times)
    pinch = np.clip(channels[:, CHANNEL["pinch"]], 0.0, 1.0)[:, None]
    curl = np.clip(channels[:, CHANNEL["curl"]], 0.0, 1.0)[:, None]
    grip = PINCH_WEIGHT * pinch + (1.0 - PINCH_WEIGHT) * curl
    finger = plan.finger_open + grip * (plan.finger_closed - plan.finger_open)
    finger = np.clip(finger + rng.normal(0.0, 0.5, finger.shape), 0.0, 160.0)
    return times, channels, finger
