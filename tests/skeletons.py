"""Synthetic skeletons built from chosen joint angles (for known-answer kinematics tests)."""

from __future__ import annotations

import numpy as np

from worker.pipeline.camera import camera_to_world
from worker.pipeline.kinematics import ANGLE_NAMES
from worker.pipeline.pose.base import BODY_INDEX, PoseSequence

FINGERS = ("index", "middle", "ring", "little")


def rotate(v: np.ndarray, axis: np.ndarray, deg: float) -> np.ndarray:
    """Rodrigues: rotate vector v about unit ``axis`` by ``deg`` degrees."""
    axis = axis / np.linalg.norm(axis)
    t = np.radians(deg)
    return v * np.cos(t) + np.cross(axis, v) * np.sin(t) + axis * np.dot(axis, v) * (1 - np.cos(t))


def build_frame(angles: dict[str, float], side: str = "right") -> tuple[np.ndarray, np.ndarray]:
    """World-frame (y down = gravity) body (8, 3) and hand (21, 3) with the given 18 angles."""
    up = np.array([0.0, -1.0, 0.0])
    lateral = np.array([1.0, 0.0, 0.0]) if side == "right" else np.array([-1.0, 0.0, 0.0])
    # Trunk leans forward (+z) by `trunk` degrees from vertical.
    trunk_dir = rotate(up, np.array([1.0, 0, 0]), angles["trunk"])
    mid_hip = np.zeros(3)
    mid_sh = mid_hip + 0.5 * trunk_dir
    sh = {s: mid_sh + (0.19 if s == side else -0.19) * lateral for s in ("left", "right")}
    hip = {s: mid_hip + (0.15 if s == side else -0.15) * lateral for s in ("left", "right")}
    down = hip[side] - sh[side]
    # Upper arm: swing forward from the trunk line by `shoulder`, in a plane containing `down`.
    swing_axis = np.cross(down, np.array([0.0, 0.0, 1.0]) + 0.3 * lateral)
    u = rotate(down / np.linalg.norm(down), swing_axis, angles["shoulder"])
    elbow = sh[side] + 0.30 * u
    f = rotate(u, np.cross(u, lateral + np.array([0, 0.2, 0])), angles["elbow"])
    wrist = elbow + 0.26 * f
    palm = rotate(f, np.cross(f, np.array([0.1, 1.0, 0.3])), angles["wrist"])
    body = np.zeros((8, 3))
    for s in ("left", "right"):
        body[BODY_INDEX[f"{s}_shoulder"]] = sh[s]
        body[BODY_INDEX[f"{s}_hip"]] = hip[s]
    body[BODY_INDEX[f"{side}_elbow"]] = elbow
    body[BODY_INDEX[f"{side}_wrist"]] = wrist
    other = "left" if side == "right" else "right"
    body[BODY_INDEX[f"{other}_elbow"]] = sh[other] + 0.3 * (hip[other] - sh[other])
    body[BODY_INDEX[f"{other}_wrist"]] = body[BODY_INDEX[f"{other}_elbow"]] + [0, 0, 0.25]
    return body, _hand(angles, wrist, palm)


def _hand(angles: dict[str, float], wrist: np.ndarray, palm: np.ndarray) -> np.ndarray:
    palm = palm / np.linalg.norm(palm)
    across = np.cross(palm, np.array([0.0, 0.0, 1.0]))
    if np.linalg.norm(across) < 1e-6:
        across = np.cross(palm, np.array([1.0, 0.0, 0.0]))
    across /= np.linalg.norm(across)
    flex_axis = across  # fingers curl about the axis across the palm
    hand = np.zeros((21, 3))
    hand[0] = wrist
    for j, finger in enumerate(FINGERS):
        base = 1 + 4 * (j + 1)
        offset = (j - 1.0) * 0.02 * across
        d = palm + offset * 3  # slightly splayed metacarpal direction
        d /= np.linalg.norm(d)
        hand[base] = wrist + 0.085 * d
        # Curl axis across the palm, made perpendicular to this finger so angles are exact.
        axis = flex_axis - np.dot(flex_axis, d) * d
        seg = d
        lengths = (0.045, 0.028, 0.022)
        for k, (joint, length) in enumerate(zip(("mcp", "pip", "dip"), lengths, strict=True)):
            seg = rotate(seg, axis, angles[f"{finger}_{joint}"])
            hand[base + k + 1] = hand[base + k] + length * seg
    # Thumb: CMC off to the side, flexes about the palm direction.
    cmc = wrist + 0.03 * palm - 0.025 * across
    d = 0.6 * palm - 0.8 * across
    d /= np.linalg.norm(d)
    hand[1] = cmc
    hand[2] = cmc + 0.04 * d
    normal = np.cross(palm, across)  # perpendicular to the thumb's plane of flexion
    seg = rotate(d, normal, angles["thumb_mcp"])
    hand[3] = hand[2] + 0.032 * seg
    seg = rotate(seg, normal, angles["thumb_ip"])
    hand[4] = hand[3] + 0.028 * seg
    return hand


def random_angles(rng: np.random.Generator) -> dict[str, float]:
    """Anatomically plausible angles for every ANGLE_NAMES entry."""
    out = {n: float(rng.uniform(5, 80)) for n in ANGLE_NAMES}
    out.update(
        shoulder=float(rng.uniform(10, 100)), elbow=float(rng.uniform(10, 120)),
        wrist=float(rng.uniform(5, 50)), trunk=float(rng.uniform(0, 30)),
    )  # fmt: skip
    return out


def camera_sequence(
    frames: list[dict[str, float]], pitch_deg: float, roll_deg: float = 0.0, side: str = "right"
) -> PoseSequence:
    """PoseSequence in the camera frame of a camera pitched by ``pitch_deg``."""
    R = camera_to_world(pitch_deg, roll_deg)
    bodies, hands = zip(*(build_frame(a, side) for a in frames), strict=True)
    body_cam = np.stack(bodies) @ R  # world = R @ cam  =>  cam = R.T @ world
    hand_cam = np.stack(hands) @ R
    T = len(frames)
    return PoseSequence(
        times_s=np.arange(T) / 22.0,
        body_world=body_cam,
        body_image=np.zeros((T, 8, 2)),
        body_visibility=np.ones((T, 8)),
        hand_world=hand_cam,
        hand_image=np.zeros((T, 21, 2)),
        hand_score=np.ones(T),
        notes=("",) * T,
        hand=side,  # type: ignore[arg-type]
        backend="synthetic",
        image_size=(1920, 1080),
    )
