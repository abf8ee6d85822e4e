"""Impaired variants of the healthy movement. SYNTHETIC DATA.

Each condition edits a subject's ``MovementPlan`` with a severity knob s (0 = healthy,
1 = marked; larger values extrapolate). ``slow_cycles`` changes only the tempo: the score is
frame-wise and carries no timing (paper §3.2: the BBT count already measures speed), so it is
expected to stay near healthy. ``jerky_movement`` and ``failed_grasps`` are for the movement
analysis (``worker.pipeline.movement``): smoothness and the block count have something to find.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from worker.pipeline.synth.movement import CHANNEL, MovementPlan, Subject, healthy_plan

HEALTHY = "healthy"


def _trunk_compensation(p: MovementPlan, s: float) -> None:
    reach = np.clip((90.0 - p.keys[:, CHANNEL["elbow"]]) / 45.0, 0.0, 1.0)  # extended = reaching
    p.keys[:, CHANNEL["trunk"]] += s * (15.0 + 30.0 * reach)
    p.keys[:, CHANNEL["lean"]] += s * 8.0
    p.keys[:, CHANNEL["shoulder"]] -= s * 12.0
    p.keys[:, CHANNEL["elbow"]] += s * 10.0


def _reduced_elbow_extension(p: MovementPlan, s: float) -> None:
    elbow = p.keys[:, CHANNEL["elbow"]]
    p.keys[:, CHANNEL["elbow"]] = elbow + s * 0.9 * np.clip(105.0 - elbow, 0.0, None)
    p.keys[:, CHANNEL["shoulder"]] += s * 18.0
    p.keys[:, CHANNEL["trunk"]] += s * 4.0


def _flexed_fingers(p: MovementPlan, s: float) -> None:
    p.finger_open = p.finger_open + s * 0.9 * (p.finger_closed - p.finger_open + 15.0)
    p.finger_closed = p.finger_closed + s * 15.0


def _wrist_flexion(p: MovementPlan, s: float) -> None:
    p.keys[:, CHANNEL["wrist"]] += s * 55.0


def _slow_cycles(p: MovementPlan, s: float) -> None:
    p.period_s *= 1.0 + 2.0 * s
    p.hold_s = 0.6 * s


def _jerky_movement(p: MovementPlan, s: float) -> None:
    p.period_s *= 1.0 + 0.5 * s
    p.jerk_deg = 6.0 * s


def _failed_grasps(p: MovementPlan, s: float) -> None:
    p.period_s *= 1.0 + 0.3 * s
    p.fail_rate = min(0.6, 0.35 * s)


@dataclass(frozen=True)
class Condition:
    """An impaired variant: what it models and how severity s changes a subject's movement."""

    description: str
    apply: Callable[[MovementPlan, float], None]
    changes_posture: bool = True


CONDITIONS: dict[str, Condition] = {
    "trunk_compensation": Condition(
        "leans the trunk forward and sideways to reach, with less shoulder elevation",
        _trunk_compensation,
    ),
    "reduced_elbow_extension": Condition(
        "cannot straighten the elbow (≥ ~100° at s=1); lifts the shoulder and trunk instead",
        _reduced_elbow_extension,
    ),
    "flexed_fingers": Condition(
        "fingers stay flexed: the hand barely opens before the grasp or at release",
        _flexed_fingers,
    ),
    "wrist_flexion": Condition("the wrist stays flexed (+55° at s=1)", _wrist_flexion),
    "slow_cycles": Condition(
        "slower cycles with pauses, same postures (the frame-wise score should stay healthy)",
        _slow_cycles,
        changes_posture=False,
    ),
    "jerky_movement": Condition(
        "slower, jerky movement: 2-6 Hz corrective submovements of the arm (SPARC drops)",
        _jerky_movement,
        changes_posture=False,  # a few degrees of wobble: a timing feature, not a posture
    ),
    "failed_grasps": Condition(
        "some grasps fail (35 % at s=1): the block drops over the start compartment and the "
        "hand tries again, so fewer blocks cross than attempts are made",
        _failed_grasps,
        changes_posture=False,
    ),
}


def check_condition(condition: str) -> None:
    """Raises ValueError unless ``condition`` is "healthy" or a key of CONDITIONS."""
    if condition != HEALTHY and condition not in CONDITIONS:
        raise ValueError(
            f"unknown condition {condition!r}; choose healthy or one of "
            f"{', '.join(sorted(CONDITIONS))}"
        )


def movement_plan(subject: Subject, condition: str, severity: float) -> MovementPlan:
    """The subject's movement under ``condition`` at ``severity`` (0 = healthy, 1 = marked).

    Raises:
        ValueError: an unknown condition.
    """
    check_condition(condition)
    plan = healthy_plan(subject)
    if condition != HEALTHY:
        CONDITIONS[condition].apply(plan, float(severity))
    return plan
