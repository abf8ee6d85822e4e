"""Stage 4, kinematics: gravity-align keypoints and compute the 18 joint angles (DESIGN §3.4).

Axes and the camera's orientation: ``worker.pipeline.camera``.

Angles are unsigned 3D angles between adjacent segment vectors, in degrees, 0 = straight.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from worker.pipeline.camera import camera_to_world
from worker.pipeline.pose.base import BODY_INDEX, HAND_JOINTS, Hand, PoseSequence

FINGER_ANGLES: tuple[str, ...] = (
    *tuple(
        f"{finger}_{joint}"
        for finger in ("index", "middle", "ring", "little")
        for joint in ("mcp", "pip", "dip")
    ),
    "thumb_mcp",
    "thumb_ip",
)
ARM_ANGLES: tuple[str, ...] = ("shoulder", "elbow", "wrist", "trunk")
ANGLE_NAMES: tuple[str, ...] = FINGER_ANGLES + ARM_ANGLES
N_FINGER = len(FINGER_ANGLES)  # 14
N_ANGLES = len(ANGLE_NAMES)  # 18
UP = np.array([0.0, -1.0, 0.0])

_H = {name: i for i, name in enumerate(HAND_JOINTS)}


def _finger_triplets() -> list[tuple[int, int, int, int]]:
    """(a, b, c, d): angle between b−a and d−c... expressed as joints (prev, joint, next)."""
    out: list[tuple[int, int, int, int]] = []
    for finger in ("index", "middle", "ring", "little"):
        chain = [_H["wrist"]] + [_H[f"{finger}_{j}"] for j in ("mcp", "pip", "dip", "tip")]
        out += [(chain[i], chain[i + 1], chain[i + 1], chain[i + 2]) for i in range(3)]
    thumb = [_H[f"thumb_{j}"] for j in ("cmc", "mcp", "ip", "tip")]
    out += [(thumb[i], thumb[i + 1], thumb[i + 1], thumb[i + 2]) for i in range(2)]
    return out


# For each finger angle: segment u = p[b] - p[a], segment v = p[d] - p[c].
FINGER_SEGMENTS = np.array(_finger_triplets())


def align_to_gravity(points: np.ndarray, pitch_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """Rotate camera-frame points (..., 3) metres into the world frame (same shape)."""
    points = np.asarray(points, dtype=float)
    if points.shape[-1] != 3:
        raise ValueError(f"points must end in 3 coordinates, got shape {points.shape}")
    return points @ camera_to_world(pitch_deg, roll_deg).T


def angle_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unsigned angle in degrees between vectors u and v (..., 3); NaN where either is ~0 or NaN.

    Uses atan2(|u×v|, u·v), accurate near 0° and 180° where arccos is not.
    """
    cross = np.linalg.norm(np.cross(u, v), axis=-1)
    dot = np.einsum("...i,...i->...", u, v)
    nu, nv = np.linalg.norm(u, axis=-1), np.linalg.norm(v, axis=-1)
    with np.errstate(invalid="ignore"):
        out = np.degrees(np.arctan2(cross, dot))
    return np.where((nu > 1e-9) & (nv > 1e-9), out, np.nan)


def finger_angles(hand: np.ndarray) -> np.ndarray:
    """The 14 finger flexion angles.

    Args:
        hand: (T, 21, 3) hand keypoints in MediaPipe order, any metric frame.

    Returns:
        (T, 14) degrees in FINGER_ANGLES order; a straight finger reads 0.
    """
    hand = np.asarray(hand, dtype=float)
    if hand.ndim != 3 or hand.shape[1:] != (21, 3):
        raise ValueError(f"hand must be (T, 21, 3), got {hand.shape}")
    a, b, c, d = FINGER_SEGMENTS.T
    return angle_between(hand[:, b] - hand[:, a], hand[:, d] - hand[:, c])


def arm_angles(body: np.ndarray, middle_mcp: np.ndarray, side: Hand) -> np.ndarray:
    """Shoulder, elbow, wrist and trunk angles of the tested side.

    Args:
        body: (T, 8, 3) world-frame body joints, BODY_JOINTS order (gravity-aligned: the trunk
            angle is measured against UP).
        middle_mcp: (T, 3) the tested hand's middle-finger MCP in the same frame.
        side: the tested side.

    Returns:
        (T, 4) degrees: shoulder = ∠(elbow−shoulder, hip−shoulder), elbow = ∠(elbow−shoulder,
        wrist−elbow), wrist = ∠(wrist−elbow, middle MCP−wrist), trunk = ∠(mid-shoulder −
        mid-hip, up).
    """
    body = np.asarray(body, dtype=float)
    if body.ndim != 3 or body.shape[1:] != (8, 3):
        raise ValueError(f"body must be (T, 8, 3), got {body.shape}")
    sh, el, wr, hip = (
        body[:, BODY_INDEX[f"{side}_{j}"]] for j in ("shoulder", "elbow", "wrist", "hip")
    )
    mid_sh = 0.5 * (body[:, BODY_INDEX["left_shoulder"]] + body[:, BODY_INDEX["right_shoulder"]])
    mid_hip = 0.5 * (body[:, BODY_INDEX["left_hip"]] + body[:, BODY_INDEX["right_hip"]])
    return np.stack(
        [
            angle_between(el - sh, hip - sh),
            angle_between(el - sh, wr - el),
            angle_between(wr - el, middle_mcp - wr),
            angle_between(mid_sh - mid_hip, np.broadcast_to(UP, mid_sh.shape)),
        ],
        axis=1,
    )


@dataclass(frozen=True)
class KinematicsParams:
    """When a frame counts as tracked.

    Attributes:
        min_arm_visibility: tested shoulder, elbow and wrist must be at least this visible.
        min_hand_score: tested hand detection confidence needed.
    """

    min_arm_visibility: float = 0.5
    min_hand_score: float = 0.5


@dataclass(frozen=True)
class Angles:
    """Per-frame joint angles of one recording.

    Attributes:
        times_s: (T,) seconds.
        values: (T, 18) degrees, ANGLE_NAMES order; NaN where not computable.
        valid: (T,) bool, frame fully tracked (all 18 angles finite and thresholds met).
        pitch_deg, roll_deg: the calibration applied.
        calibrated: False when pitch/roll were not measured (identity alignment).
        world_body: (T, 8, 3) and world_hand: (T, 21, 3), the gravity-aligned keypoints.
    """

    times_s: np.ndarray
    values: np.ndarray
    valid: np.ndarray
    pitch_deg: float
    roll_deg: float
    calibrated: bool
    world_body: np.ndarray
    world_hand: np.ndarray


def compute_angles(
    pose: PoseSequence,
    pitch_deg: float | None = None,
    roll_deg: float = 0.0,
    params: KinematicsParams | None = None,
) -> Angles:
    """Gravity-align a pose sequence and compute its 18 angles with a validity mask.

    Args:
        pose: the recording's poses (camera frame).
        pitch_deg: camera pitch from calibration; ``None`` = not calibrated (identity, flagged).
        roll_deg: camera roll.
        params: tracking thresholds.

    Returns:
        Angles; invalid frames keep whatever angles could be computed but are never filled in.
    """
    params = params or KinematicsParams()
    calibrated = pitch_deg is not None
    pitch = float(pitch_deg) if pitch_deg is not None else 0.0
    roll = float(roll_deg) if calibrated else 0.0
    body = align_to_gravity(pose.body_world, pitch, roll)
    hand = align_to_gravity(pose.hand_world, pitch, roll)
    values = np.concatenate(
        [finger_angles(hand), arm_angles(body, hand[:, _H["middle_mcp"]], pose.hand)], axis=1
    )
    side = [BODY_INDEX[f"{pose.hand}_{j}"] for j in ("shoulder", "elbow", "wrist")]
    arm_seen = (pose.body_visibility[:, side] >= params.min_arm_visibility).all(axis=1)
    valid = np.isfinite(values).all(axis=1) & arm_seen & (pose.hand_score >= params.min_hand_score)
    return Angles(
        times_s=pose.times_s.copy(),
        values=values,
        valid=valid,
        pitch_deg=pitch,
        roll_deg=roll,
        calibrated=calibrated,
        world_body=body,
        world_hand=hand,
    )
