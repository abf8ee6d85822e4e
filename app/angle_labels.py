"""The 18 joint angles in words: what each one measures, for the pages and exports.

Names are those of ``worker.pipeline.kinematics.ANGLE_NAMES`` (DESIGN §3.4). Every angle is an
unsigned 3D angle between two adjacent segments, in degrees, 0 = straight (in line).
"""

from __future__ import annotations

from worker.pipeline.kinematics import ANGLE_NAMES, ARM_ANGLES, FINGER_ANGLES

_JOINT = {
    "mcp": "MCP flexion (knuckle)",
    "pip": "PIP flexion (middle joint)",
    "dip": "DIP flexion (end joint)",
    "ip": "IP flexion (end joint)",
}
_ARM = {
    "shoulder": "shoulder: upper arm away from the trunk",
    "elbow": "elbow flexion",
    "wrist": "wrist: palm bent from the forearm line",
    "trunk": "trunk flexion from vertical",
}
_ARM_MEANS = {
    "shoulder": "angle between the upper arm and the trunk line (shoulder to hip); 0 = arm "
    "hanging along the trunk",
    "elbow": "angle between upper arm and forearm; 0 = elbow straight",
    "wrist": "angle between the forearm and the palm (wrist to middle knuckle); 0 = in line",
    "trunk": "lean of the trunk (mid-hip to mid-shoulder) from gravity's vertical; "
    "0 = upright; the only angle the camera calibration changes",
}


def label(name: str) -> str:
    """Short words for an angle: "index finger PIP flexion (middle joint)"."""
    if name in _ARM:
        return _ARM[name]
    finger, joint = name.split("_")
    return f"{finger}{'' if finger == 'thumb' else ' finger'} {_JOINT[joint]}"


def meaning(name: str) -> str:
    """What the angle measures, one sentence fragment."""
    if name in _ARM_MEANS:
        return _ARM_MEANS[name]
    finger, joint = name.split("_")
    return f"bend of the {finger}'s {joint.upper()} joint between its two segments; 0 = straight"


def short(name: str) -> str:
    """A chart tick: the arm words, or "index PIP" for a finger joint."""
    if name in _ARM:
        return _ARM[name]
    finger, joint = name.split("_")
    return f"{finger} {joint.upper()}"


LABELS: dict[str, str] = {n: label(n) for n in ANGLE_NAMES}
SHORT: dict[str, str] = {n: short(n) for n in ANGLE_NAMES}
ARM = ARM_ANGLES
FINGERS = FINGER_ANGLES
