"""Stage 4, kinematics: gravity-align keypoints and compute the 18 joint angles (DESIGN §3.4).

Axes and the camera's orientation: ``worker.pipeline.camera``.

Angles are unsigned 3D angles between adjacent segment vectors, in degrees, 0 = straight.
The keypoints are filtered over time first (``worker.pipeline.filtering``; settings in
``KinematicsParams.filtering``), and fingers whose 3D disagrees with the 2D image are not scored.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from worker.pipeline import filtering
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


# A pose frame whose note contains this was filled in by the pose stage, not measured.
NOT_MEASURED = "interpolated"


@dataclass(frozen=True)
class KinematicsParams:
    """When a frame counts as tracked, and how keypoints are filtered.

    Attributes:
        min_arm_visibility: tested shoulder, elbow and wrist must be at least this visible.
        min_hand_score: tested hand detection confidence needed.
        filtering: temporal filtering and depth checks (``filtering.FilterParams``).
    """

    min_arm_visibility: float = 0.5
    min_hand_score: float = 0.5
    filtering: filtering.FilterParams = field(default_factory=filtering.FilterParams)


@dataclass(frozen=True)
class Angles:
    """Per-frame joint angles of one recording.

    Attributes:
        times_s: (T,) seconds.
        values: (T, 18) degrees, ANGLE_NAMES order; NaN where not computable.
        valid: (T,) bool, frame fully tracked (all 18 angles finite and thresholds met).
        pitch_deg, roll_deg: the calibration applied.
        calibrated: False when pitch/roll were not measured (identity alignment).
        world_body: (T, 8, 3) and world_hand: (T, 21, 3), the gravity-aligned keypoints
            (as measured, before filtering).
        raw_values: (T, 18) degrees from the unfiltered keypoints (NaN where not measured).
        doubtful: (T, 5) bool, fingers (``filtering.FINGER_JOINTS`` order) whose 3D disagreed
            with the 2D image; their angles are NaN and the frame invalid.
        filtering: the settings used, "noise_deg" per angle and counts (summary.json).
    """

    times_s: np.ndarray
    values: np.ndarray
    valid: np.ndarray
    pitch_deg: float
    roll_deg: float
    calibrated: bool
    world_body: np.ndarray
    world_hand: np.ndarray
    raw_values: np.ndarray | None = None
    doubtful: np.ndarray | None = None
    filtering: dict[str, Any] = field(default_factory=dict)


def _all_angles(body: np.ndarray, hand: np.ndarray, side: Hand) -> np.ndarray:
    """(T, 18) degrees from world-frame body (T, 8, 3) and hand (T, 21, 3)."""
    return np.concatenate(
        [finger_angles(hand), arm_angles(body, hand[:, _H["middle_mcp"]], side)], axis=1
    )


# The finger angles (columns of FINGER_ANGLES) that use each finger's keypoints.
_FINGER_COLUMNS = {
    f: [i for i, n in enumerate(FINGER_ANGLES) if n.startswith(f + "_")]
    for f in filtering.FINGER_JOINTS
}


def _filtered_keypoints(
    pose: PoseSequence, measured: np.ndarray, params: KinematicsParams
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame body (T, 8, 3) and hand (T, 21, 3), filtered over time (NaN where not
    measured); the hand's wrist sits on the filtered body wrist, as in the pose stage."""
    fp = params.filtering
    body, hand = pose.body_world, pose.hand_world
    fs = float(1.0 / np.median(np.diff(pose.times_s)))
    body_ok = measured & np.isfinite(body).all(axis=(1, 2))
    hand_ok = measured & np.isfinite(hand).all(axis=(1, 2))
    hand_ok &= pose.hand_score >= params.min_hand_score
    body_f = filtering.filter_body(body, pose.body_image, body_ok, fs, fp)
    wrist = body_f[:, BODY_INDEX[f"{pose.hand}_wrist"]]
    hand_f = filtering.filter_hand(hand, pose.hand_image, hand_ok, fs, fp) + wrist[:, None]
    return body_f, hand_f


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
        params: tracking thresholds and filtering settings.

    Returns:
        Angles from the filtered keypoints; invalid frames keep whatever angles could be
        computed but are never filled in. Frames whose pose note says "interpolated" are not
        measured (NaN, invalid); fingers whose 3D contradicts the 2D (``Angles.doubtful``) are
        NaN on that frame, so the frame is invalid.
    """
    params = params or KinematicsParams()
    fp = params.filtering
    calibrated = pitch_deg is not None
    pitch = float(pitch_deg) if pitch_deg is not None else 0.0
    roll = float(roll_deg) if calibrated else 0.0
    body = align_to_gravity(pose.body_world, pitch, roll)
    hand = align_to_gravity(pose.hand_world, pitch, roll)
    measured = np.array([NOT_MEASURED not in n.lower() for n in pose.notes], dtype=bool)
    measured = measured.reshape(len(pose))
    raw = _all_angles(body, hand, pose.hand)
    raw[~measured] = np.nan
    values = raw.copy()
    if fp.method != "none" and len(pose) > 1:
        # Filtered in the camera frame, so the calibration changes nothing but the rotation.
        body_f, hand_f = _filtered_keypoints(pose, measured, params)
        values = _all_angles(
            align_to_gravity(body_f, pitch, roll), align_to_gravity(hand_f, pitch, roll), pose.hand
        )
    doubtful = np.zeros((len(pose), len(filtering.FINGER_JOINTS)), dtype=bool)
    if fp.depth_check:
        # the same tracks as filter_hand's (a low-score frame splits a track in both)
        hand_ok = measured & (pose.hand_score >= params.min_hand_score)
        doubtful = filtering.depth_doubts(pose.hand_world, pose.hand_image, fp, hand_ok)
        for f, name in enumerate(filtering.FINGER_JOINTS):
            values[np.ix_(doubtful[:, f], np.array(_FINGER_COLUMNS[name]))] = np.nan
    side = [BODY_INDEX[f"{pose.hand}_{j}"] for j in ("shoulder", "elbow", "wrist")]
    arm_seen = (pose.body_visibility[:, side] >= params.min_arm_visibility).all(axis=1)
    valid = np.isfinite(values).all(axis=1) & arm_seen & (pose.hand_score >= params.min_hand_score)
    report = {
        **fp.as_dict(),
        "noise_deg": filtering.noise_deg(raw[valid], values[valid], ANGLE_NAMES)
        if fp.method != "none"
        else dict.fromkeys(ANGLE_NAMES, None),
        "doubtful_frames": int(doubtful.any(axis=1).sum()),
        "not_measured_frames": int((~measured).sum()),
    }
    return Angles(
        times_s=pose.times_s.copy(),
        values=values,
        valid=valid,
        pitch_deg=pitch,
        roll_deg=roll,
        calibrated=calibrated,
        world_body=body,
        world_hand=hand,
        raw_values=raw,
        doubtful=doubtful,
        filtering=report,
    )
