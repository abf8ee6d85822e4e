"""Synthetic Box and Block Test recordings, for tests, benchmarks and the demo. SYNTHETIC DATA.

A seated subject faces the camera and repeats a reach–grasp–transport–release cycle. Joint
angles (trunk lean, shoulder elevation and plane, elbow, wrist, 14 finger flexions) are drawn as
smooth keyframed curves with per-subject variation (body size, posture offsets, grip style,
tempo) and per-cycle jitter; 3D body (BODY_JOINTS) and hand (HAND_JOINTS) keypoints follow by
forward kinematics, get pose-estimator-like noise and tracking dropouts, are seen by a camera
pitched down by a random angle, and then go through the SAME code as real pose output
(``kinematics.compute_angles``) and the same writers as ``bbt analyze``.

Axes. World: x right (the camera's), y down along gravity, z forward away from the camera; the
subject sits at the origin (mid-hip) facing the camera (−z), so their right side is at −x.
Camera frame: OpenCV axes, ``camera = R.T @ world`` with ``R = kinematics.camera_to_world``.
Metres, 22 fps.

Impaired variants (``CONDITIONS``) change the posture with a severity knob s (0 = healthy,
1 = marked; larger values extrapolate). ``slow_cycles`` changes only the tempo: the score is
frame-wise and carries no timing (paper §3.2: the BBT count already measures speed), so it is
expected to stay near healthy.
"""

from __future__ import annotations

import csv
import logging
import zlib
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from worker.pipeline.artifacts import (
    ANGLES_CSV,
    KEYPOINTS_NPZ,
    SUMMARY_JSON,
    AngleTable,
    _versions,
    angle_stats,
    write_angles_csv,
    write_keypoints,
    write_summary,
)
from worker.pipeline.kinematics import Angles, camera_to_world, compute_angles
from worker.pipeline.pose.base import BODY_INDEX, J_BODY, J_HAND, Hand, PoseSequence

log = logging.getLogger(__name__)

FPS = 22.0
GENERATOR = "bbt-synth/1"
MANIFEST = "manifest.csv"
MANIFEST_COLUMNS = ("folder", "subject_id", "condition", "severity", "synthetic")
IMAGE_SIZE = (1920, 1080)
FOCAL_PX = 1400.0

# Keyframe phases of one cycle and the healthy value of each channel there (degrees; grips
# 0 = open .. 1 = closed). Phases: start above the near compartment, reach into it, grasp,
# lift, over the partition, release, return.
PHASES = np.array([0.0, 0.2, 0.32, 0.5, 0.66, 0.78])
CHANNELS = ("trunk", "lean", "shoulder", "plane", "elbow", "wrist", "pinch", "curl")
_C = {name: i for i, name in enumerate(CHANNELS)}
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


# ---- impaired variants ------------------------------------------------------------------------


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


def _trunk_compensation(p: MovementPlan, s: float) -> None:
    reach = np.clip((90.0 - p.keys[:, _C["elbow"]]) / 45.0, 0.0, 1.0)  # extended = reaching
    p.keys[:, _C["trunk"]] += s * (15.0 + 30.0 * reach)
    p.keys[:, _C["lean"]] += s * 8.0
    p.keys[:, _C["shoulder"]] -= s * 12.0
    p.keys[:, _C["elbow"]] += s * 10.0


def _reduced_elbow_extension(p: MovementPlan, s: float) -> None:
    elbow = p.keys[:, _C["elbow"]]
    p.keys[:, _C["elbow"]] = elbow + s * 0.9 * np.clip(105.0 - elbow, 0.0, None)
    p.keys[:, _C["shoulder"]] += s * 18.0
    p.keys[:, _C["trunk"]] += s * 4.0


def _flexed_fingers(p: MovementPlan, s: float) -> None:
    p.finger_open = p.finger_open + s * 0.9 * (p.finger_closed - p.finger_open + 15.0)
    p.finger_closed = p.finger_closed + s * 15.0


def _wrist_flexion(p: MovementPlan, s: float) -> None:
    p.keys[:, _C["wrist"]] += s * 55.0


def _slow_cycles(p: MovementPlan, s: float) -> None:
    p.period_s *= 1.0 + 2.0 * s
    p.hold_s = 0.6 * s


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
}
HEALTHY = "healthy"


def _plan(subject: Subject, condition: str, severity: float) -> MovementPlan:
    base = HEALTHY_KEYS + subject.key_offset
    mean = base.mean(axis=0)
    keys = mean + (base - mean) * subject.key_gain
    plan = MovementPlan(
        keys, subject.finger_open.copy(), subject.finger_closed.copy(), subject.period_s
    )
    if condition != HEALTHY:
        if condition not in CONDITIONS:
            raise ValueError(
                f"unknown condition {condition!r}; choose healthy or one of "
                f"{', '.join(sorted(CONDITIONS))}"
            )
        CONDITIONS[condition].apply(plan, float(severity))
    return plan


# ---- curves ---------------------------------------------------------------------------------


def drive_angles(
    plan: MovementPlan, duration_s: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample the keyframed cycle at 22 fps.

    Returns:
        times (T,) s, channels (T, 8) in CHANNELS order, finger (T, 14) degrees.
    """
    from scipy.interpolate import PchipInterpolator

    n = max(round(duration_s * FPS), 2)
    times = np.arange(n) / FPS
    knots_t: list[float] = []
    knots_v: list[np.ndarray] = []
    t = -rng.uniform(0.0, plan.period_s)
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
    pinch = np.clip(channels[:, _C["pinch"]], 0.0, 1.0)[:, None]
    curl = np.clip(channels[:, _C["curl"]], 0.0, 1.0)[:, None]
    grip = PINCH_WEIGHT * pinch + (1.0 - PINCH_WEIGHT) * curl
    finger = plan.finger_open + grip * (plan.finger_closed - plan.finger_open)
    finger = np.clip(finger + rng.normal(0.0, 0.5, finger.shape), 0.0, 160.0)
    return times, channels, finger


# ---- forward kinematics --------------------------------------------------------------------


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _perp(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Unit component of v orthogonal to the unit vector ``axis`` (both (T, 3))."""
    return _unit(v - np.sum(v * axis, axis=-1, keepdims=True) * axis)


def _bend(u: np.ndarray, q: np.ndarray, deg: np.ndarray) -> np.ndarray:
    """Rotate unit u towards unit q (⊥ u) by ``deg`` (T,)."""
    r = np.radians(deg)[:, None]
    return np.cos(r) * u + np.sin(r) * q


def forward_kinematics(
    channels: np.ndarray, finger: np.ndarray, scale: float = 1.0, hand_scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """World-frame keypoints of a seated subject whose RIGHT hand does the test.

    Args:
        channels: (T, 8) degrees in CHANNELS order (grips unused here).
        finger: (T, 14) finger flexions, FINGER_ANGLES order.
        scale, hand_scale: body and hand size factors.

    Returns:
        body (T, 8, 3) and hand (T, 21, 3), metres, world frame (module docstring), mid-hip at
        the origin. By construction the elbow and finger angles that ``kinematics`` measures
        equal the inputs, the wrist angle equals the wrist flexion, and shoulder and trunk are
        within a few degrees of theirs.
    """
    T = len(channels)
    c = {name: channels[:, i] for i, name in enumerate(CHANNELS)}
    th, la = np.radians(c["trunk"]), np.radians(c["lean"])
    fwd0 = np.array([0.0, 0.0, -1.0])
    left0 = np.array([1.0, 0.0, 0.0])
    up = _unit(
        np.cos(th)[:, None] * np.array([0.0, -1.0, 0.0])
        + np.sin(th)[:, None] * fwd0
        - np.sin(la)[:, None] * left0  # + lean = towards the tested (right) side
    )
    left = _perp(np.broadcast_to(left0, (T, 3)), up)
    fwd = np.cross(left, up)
    out = -left  # the right arm's outward direction
    hip_half, sh_half, trunk_len = 0.13 * scale, 0.18 * scale, 0.48 * scale
    l_upper, l_fore = 0.30 * scale, 0.26 * scale
    mid_sh = trunk_len * up
    r_sh, l_sh = mid_sh - sh_half * left, mid_sh + sh_half * left
    a, p = np.radians(c["shoulder"])[:, None], np.radians(c["plane"])[:, None]
    upper = _unit(np.cos(a) * -up + np.sin(a) * (np.cos(p) * fwd + np.sin(p) * out))
    r_el = r_sh + l_upper * upper
    fore = _bend(upper, _perp(fwd + 0.6 * up - 0.3 * out, upper), c["elbow"])
    r_wr = r_el + l_fore * fore
    palmar0 = _unit(-up - 0.2 * out)
    palm = _bend(fore, _perp(palmar0, fore), c["wrist"])
    palmar = _perp(palmar0, palm)
    thumb_side = _unit(np.cross(palm, palmar))
    # Non-tested arm resting on the table.
    l_el = l_sh + l_upper * _unit(-0.8 * up + 0.5 * fwd + 0.15 * left)
    l_wr = l_el + l_fore * _unit(fwd + 0.2 * up - 0.3 * left)
    hips = np.broadcast_to([[-hip_half, 0.0, 0.0], [hip_half, 0.0, 0.0]], (T, 2, 3))
    body = np.stack([l_sh, r_sh, l_el, r_el, l_wr, r_wr, hips[:, 1], hips[:, 0]], axis=1)

    hs = hand_scale * scale
    hand = np.zeros((T, J_HAND, 3))
    hand[:, 0] = r_wr
    # (spread angle towards the thumb, MCP distance, phalanx lengths) per finger.
    fingers = [
        (12.0, 0.092, (0.045, 0.027, 0.022)),
        (0.0, 0.095, (0.049, 0.030, 0.024)),
        (-11.0, 0.088, (0.045, 0.028, 0.023)),
        (-22.0, 0.080, (0.035, 0.022, 0.020)),
    ]
    for f, (spread, dist, lengths) in enumerate(fingers):
        w = np.radians(spread)
        u0 = _unit(np.cos(w) * palm + np.sin(w) * thumb_side)
        q = _perp(palmar, u0)
        j0 = 5 + 4 * f
        hand[:, j0] = r_wr + hs * dist * u0
        total = np.zeros(T)
        for seg in range(3):
            total = total + finger[:, 3 * f + seg]
            hand[:, j0 + seg + 1] = hand[:, j0 + seg] + hs * lengths[seg] * _bend(u0, q, total)
    hand[:, 1] = r_wr + hs * 0.03 * _unit(0.6 * palm + 0.8 * thumb_side)
    t0 = _unit(0.6 * palm + 0.6 * thumb_side + 0.4 * palmar)
    qt = _perp(palmar - thumb_side, t0)
    hand[:, 2] = hand[:, 1] + hs * 0.045 * t0
    hand[:, 3] = hand[:, 2] + hs * 0.032 * _bend(t0, qt, finger[:, 12])
    hand[:, 4] = hand[:, 3] + hs * 0.027 * _bend(t0, qt, finger[:, 12] + finger[:, 13])
    return body, hand


_MIRROR_BODY = [BODY_INDEX[n.replace("left", "@").replace("right", "left").replace("@", "right")]
                for n in BODY_INDEX]  # fmt: skip


def _mirror(body: np.ndarray, hand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Swap sides: x -> −x and left/right body joints (the hand becomes a left hand)."""
    flip = np.array([-1.0, 1.0, 1.0])
    return body[:, _MIRROR_BODY] * flip, hand * flip


# ---- one recording --------------------------------------------------------------------------


@dataclass(frozen=True)
class SyntheticRecording:
    """One generated recording, after the kinematics stage. SYNTHETIC.

    Attributes:
        subject: who; recording_id: folder name; condition, severity: what was simulated.
        pose: camera-frame PoseSequence (as a pose backend would return).
        angles: ``compute_angles`` output; pitch_deg: the simulated camera pitch.
        drive: (T, 8) the driving channels; drive_finger: (T, 14) the driving finger angles.
    """

    subject: Subject
    recording_id: str
    condition: str
    severity: float
    seed: int
    pose: PoseSequence
    angles: Angles
    pitch_deg: float
    drive: np.ndarray
    drive_finger: np.ndarray

    def table(self) -> AngleTable:
        """The angles as ``artifacts.read_angles`` would return them."""
        return AngleTable(self.angles.times_s, self.angles.values, self.angles.valid)


def _sev_tag(severity: float) -> str:
    return f"{severity:g}".replace(".", "p")


def synthetic_recording(
    seed: int,
    index: int,
    condition: str = HEALTHY,
    severity: float = 0.0,
    duration_s: float = 60.0,
    take: int = 0,
    hand: Hand | None = None,
) -> SyntheticRecording:
    """Generate subject ``index`` of ``seed`` doing one BBT minute under ``condition``.

    Args:
        seed, index: who (``make_subject``).
        condition: "healthy" or a key of CONDITIONS; severity: 0 = healthy, 1 = marked.
        duration_s: length of the recording, seconds (22 fps).
        take: a repeat number, for several recordings of one subject and condition.
        hand: force the tested hand; None = the subject's own (85 % right).

    Returns:
        The recording, its PoseSequence and its angles (through ``kinematics.compute_angles``).
    """
    if duration_s <= 0:
        raise ValueError(f"duration_s must be > 0, got {duration_s}")
    severity = 0.0 if condition == HEALTHY else float(severity)
    subject = make_subject(seed, index)
    if hand is not None:
        if hand not in ("left", "right"):
            raise ValueError(f"hand must be 'left' or 'right', got {hand!r}")
        subject = replace(subject, hand=hand)
    plan = _plan(subject, condition, severity)
    tag = zlib.crc32(f"{condition}:{severity:g}:{take}".encode())
    rng = np.random.default_rng([seed, index, 2, tag])
    times, channels, finger = drive_angles(plan, duration_s, rng)
    body, hand_pts = forward_kinematics(channels, finger, subject.scale, subject.hand_scale)
    if subject.hand == "left":
        body, hand_pts = _mirror(body, hand_pts)
    T = len(times)
    body = body + rng.normal(0.0, 0.002, body.shape)
    hand_pts = hand_pts + rng.normal(0.0, 0.0004, hand_pts.shape)
    hand_pts[:, 0] = body[:, BODY_INDEX[f"{subject.hand}_wrist"]]  # wrist on the body wrist
    pitch = float(rng.uniform(15.0, 35.0))
    R = camera_to_world(pitch)
    body_cam, hand_cam = body @ R, hand_pts @ R  # camera = R.T @ world, row-vector form
    cam_pos = np.array([0.0, -0.6, -1.25])  # camera above the table, in front of the subject
    body_img, hand_img = _project((body - cam_pos) @ R), _project((hand_pts - cam_pos) @ R)
    vis = np.clip(rng.normal(0.93, 0.03, (T, J_BODY)), 0.0, 1.0)
    score = np.clip(rng.normal(0.92, 0.03, T), 0.0, 1.0)
    notes = [""] * T
    for start in rng.choice(T, size=max(1, T // 300), replace=False):  # brief dropouts (~2 %)
        stop = min(T, start + int(rng.integers(3, 10)))
        hand_cam[start:stop] = np.nan
        hand_img[start:stop] = np.nan
        score[start:stop] = 0.0
        notes[start:stop] = ["hand not detected"] * (stop - start)
    pose = PoseSequence(
        times_s=times,
        body_world=body_cam,
        body_image=body_img,
        body_visibility=vis,
        hand_world=hand_cam,
        hand_image=hand_img,
        hand_score=score,
        notes=tuple(notes),
        hand=subject.hand,
        backend="synthetic",
        image_size=IMAGE_SIZE,
        meta={"synthetic": "true", "generator": GENERATOR},
    )
    angles = compute_angles(pose, pitch_deg=pitch)
    rec_id = f"{subject.subject_id}_{condition}_s{_sev_tag(severity)}"
    if take:
        rec_id += f"_t{take}"
    return SyntheticRecording(
        subject, rec_id, condition, severity, seed, pose, angles, pitch, channels, finger
    )


def _project(cam: np.ndarray) -> np.ndarray:
    """Pinhole projection of camera-frame points (..., 3) m to pixels (..., 2)."""
    w, h = IMAGE_SIZE
    z = np.where(cam[..., 2] > 0.05, cam[..., 2], np.nan)
    return np.stack(
        [FOCAL_PX * cam[..., 0] / z + w / 2, FOCAL_PX * cam[..., 1] / z + h / 2], axis=-1
    )


# ---- writing --------------------------------------------------------------------------------


def write_recording(rec: SyntheticRecording, folder: Path, plot: bool = True) -> Path:
    """Write ``rec`` as an analysis folder (same files as ``bbt analyze``), labelled synthetic."""
    from worker.pipeline import render

    folder.mkdir(parents=True, exist_ok=True)
    angles = rec.angles
    write_angles_csv(folder / ANGLES_CSV, angles)
    write_keypoints(folder / KEYPOINTS_NPZ, rec.pose, angles)
    with np.load(folder / KEYPOINTS_NPZ, allow_pickle=False) as npz:
        arrays: dict[str, Any] = dict(npz)
    np.savez_compressed(folder / KEYPOINTS_NPZ, **arrays, synthetic=True)
    if plot:
        render.plot_angles(
            folder / "angles.png",
            angles,
            title=f"SYNTHETIC — {rec.subject.subject_id}, {rec.condition}"
            + (f" (severity {rec.severity:g})" if rec.condition != HEALTHY else ""),
        )
    n = len(angles.valid)
    summary: dict[str, Any] = {
        "synthetic": True,
        "media": {
            "container": "synthetic",
            "codec": "none",
            "width": IMAGE_SIZE[0],
            "height": IMAGE_SIZE[1],
            "fps": FPS,
            "duration_s": round(n / FPS, 3),
            "rotation_deg": 0,
            "size_bytes": 0,
        },
        "hand": rec.subject.hand,
        "backend": {"name": "synthetic", "version": GENERATOR},
        "versions": _versions(),
        "calibration": {
            "pitch_deg": rec.pitch_deg,
            "roll_deg": 0.0,
            "method": "synthetic",
            "confidence": 1.0,
            "calibrated": True,
        },
        "frames": {
            "total": n,
            "valid": int(angles.valid.sum()),
            "valid_fraction": round(float(angles.valid.mean()), 4) if n else 0.0,
            "fps": FPS,
        },
        "angles": angle_stats(angles),
        "overlays": [],
        "warnings": ["Synthetic recording generated by bbt synth: not a real person."],
        "synthetic_info": {
            "generator": GENERATOR,
            "subject_id": rec.subject.subject_id,
            "condition": rec.condition,
            "severity": rec.severity,
            "seed": rec.seed,
            "period_s": rec.subject.period_s,
        },
    }
    write_summary(folder / SUMMARY_JSON, summary)
    return folder


def write_synthetic_set(
    out_dir: Path,
    subjects: int,
    condition: str,
    severity: float,
    seed: int,
    duration_s: float = 60.0,
    plot: bool = True,
    hand: Hand | None = None,
) -> Path:
    """Write ``subjects`` synthetic recordings (one analysis folder each) and a manifest.

    Args:
        out_dir: created if needed; gets one folder per recording and ``manifest.csv``
            (replaced: one call, one set).
        subjects: how many subjects (index 0..subjects-1 of ``seed``).
        condition: "healthy" or a key of CONDITIONS; severity: 0..1 (ignored for healthy).
        seed: different seeds make different subjects (and subject ids).
        duration_s: seconds per recording.
        plot: also write angles.png (the slow part).
        hand: force the tested hand of every recording; None = each subject's own.

    Returns:
        The manifest path. Columns: folder (relative to the manifest), subject_id, condition,
        severity, synthetic.
    """
    if subjects < 1:
        raise ValueError(f"subjects must be ≥ 1, got {subjects}")
    if condition != HEALTHY and condition not in CONDITIONS:
        raise ValueError(
            f"unknown condition {condition!r}; choose healthy or one of "
            f"{', '.join(sorted(CONDITIONS))}"
        )
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for i in range(subjects):
        rec = synthetic_recording(seed, i, condition, severity, duration_s, hand=hand)
        write_recording(rec, out_dir / rec.recording_id, plot=plot)
        rows.append((rec.recording_id, rec.subject.subject_id, condition, f"{rec.severity:g}", 1))
        log.info("synth: wrote %s", rec.recording_id)
    manifest = out_dir / MANIFEST
    with manifest.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(MANIFEST_COLUMNS)
        w.writerows(rows)
    return manifest
