"""One synthetic recording: movement -> keypoints -> a camera's view -> the real kinematics.

The subject's keypoints (``skeleton``) get pose-estimator-like noise and brief hand-tracking
dropouts, are seen by a camera pitched down by a random 15-35°, and go through the SAME code as
real pose output (``kinematics.compute_angles``). Camera frame: OpenCV axes,
``camera = R.T @ world`` with ``R = camera.camera_to_world``. Metres, 22 fps. SYNTHETIC DATA.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from worker.pipeline.artifacts import AngleTable
from worker.pipeline.camera import camera_to_world
from worker.pipeline.kinematics import Angles, compute_angles
from worker.pipeline.pose.base import BODY_INDEX, J_BODY, Hand, PoseSequence
from worker.pipeline.synth.conditions import HEALTHY, movement_plan
from worker.pipeline.synth.movement import FPS as FPS_SYNTH
from worker.pipeline.synth.movement import CycleKnots, Subject, drive_angles, make_subject
from worker.pipeline.synth.skeleton import forward_kinematics, mirror

GENERATOR = "bbt-synth/1"
IMAGE_SIZE = (1920, 1080)
FOCAL_PX = 1400.0
# Camera above the table, in front of the subject (world metres).
CAMERA_POSITION = np.array([0.0, -0.6, -1.25])


@dataclass(frozen=True)
class SyntheticRecording:
    """One generated recording, after the kinematics stage. SYNTHETIC.

    Attributes:
        subject: who; recording_id: folder name; condition, severity: what was simulated.
        seed: the subject's seed.
        pose: camera-frame PoseSequence (as a pose backend would return).
        angles: ``compute_angles`` output; pitch_deg: the simulated camera pitch.
        drive: (T, 8) the driving channels (``movement.CHANNEL`` names the columns);
        drive_finger: (T, 14) the driving finger angles, degrees.
        truth: what the generator did, for checking the movement analysis (``movement_truth``;
            ``box``: where the simulated box's partition is, ``synthetic_box``).
        box_corners_px: (4, 2) the simulated box's top rim in the image, pixels.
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
    truth: dict[str, Any] = field(default_factory=dict)
    box_corners_px: np.ndarray | None = None

    def table(self) -> AngleTable:
        """The angles as ``artifacts.read_angles`` would return them."""
        return AngleTable(self.angles.times_s, self.angles.values, self.angles.valid)


def _sev_tag(severity: float) -> str:
    return f"{severity:g}".replace(".", "p")


TRUTH_BOUNDARIES = ("start_s", "grasp_start_s", "grasp_end_s", "release_start_s",
                    "release_end_s", "end_s")  # fmt: skip


def movement_truth(knots: list[CycleKnots], duration_s: float) -> dict[str, Any]:
    """The generated cycles as the movement analysis reports them (``worker.pipeline.movement``).

    Each attempt's boundaries are its keyframes: start = the pause above the near compartment
    (keyframe 0), grasp = the hand closing (1 -> 2), release = the hand opening (3 -> 4), end =
    the next attempt's start. ``transports`` counts the attempts that carried a block across
    and whose grasp and release both lie inside the recording.
    """
    cycles = []
    for n, k in enumerate(knots):
        end = knots[n + 1].times_s[0] if n + 1 < len(knots) else k.times_s[4] + 0.25
        bounds = (*k.times_s[:5], end)
        if bounds[-1] <= 0 or bounds[0] >= duration_s:
            continue
        cycles.append({
            **{name: round(b, 4) for name, b in zip(TRUTH_BOUNDARIES, bounds, strict=True)},
            "completed": not k.failed,
            "inside": bool(k.times_s[1] >= 0 and k.times_s[4] <= duration_s),
        })  # fmt: skip
    return {
        "transports": sum(c["completed"] and c["inside"] for c in cycles),
        "attempts": sum(c["inside"] for c in cycles),
        "cycles": cycles,
    }


BOX_LENGTH_M, BOX_DEPTH_M, RIM_M, PARTITION_M = 0.537, 0.254, 0.085, 0.152  # Mathiowetz 1985


def synthetic_box(
    hand: np.ndarray, times: np.ndarray, knots: list[CycleKnots]
) -> tuple[np.ndarray, dict[str, Any]]:
    """Where the simulated box stands: the partition midway between where the hand closes and
    where it has opened again (median over the transports), the floor 2 cm below the palm at
    the grasp, the box centred on the palm's depth there.

    Args:
        hand: (T, 21, 3) noise-free world keypoints; times: (T,) s; knots: the attempts.

    Returns:
        (4, 3) world corners of the top rim, and the truth: partition x, partition top y
        (metres, world frame: y down).
    """
    palm = hand[:, [0, 5, 9, 13, 17]].mean(axis=1)
    at = lambda s: palm[int(np.clip(round(s * FPS_SYNTH), 0, len(times) - 1))]  # noqa: E731
    done = [k for k in knots if not k.failed and k.times_s[2] >= 0 and k.times_s[4] <= times[-1]]
    grasp = np.array([at(k.times_s[2]) for k in done]) if done else palm[:1]
    release = np.array([at(k.times_s[4]) for k in done]) if done else palm[:1]
    x = float(np.median(0.5 * (grasp[:, 0] + release[:, 0])))
    floor = float(np.median(grasp[:, 1])) + 0.02
    z = float(np.median(grasp[:, 2]))
    rim = floor - RIM_M
    hx, hz = BOX_LENGTH_M / 2, BOX_DEPTH_M / 2
    corners = np.array([[x - hx, rim, z - hz], [x + hx, rim, z - hz], [x + hx, rim, z + hz],
                        [x - hx, rim, z + hz]])  # fmt: skip
    return corners, {
        "partition_x_m": round(x, 4),
        "partition_top_y_m": round(floor - PARTITION_M, 4),
    }


def project_to_image(cam: np.ndarray) -> np.ndarray:
    """Pinhole projection of camera-frame points (..., 3) m to pixels (..., 2).

    Points less than 5 cm in front of the camera project to NaN.
    """
    w, h = IMAGE_SIZE
    z = np.where(cam[..., 2] > 0.05, cam[..., 2], np.nan)
    return np.stack(
        [FOCAL_PX * cam[..., 0] / z + w / 2, FOCAL_PX * cam[..., 1] / z + h / 2], axis=-1
    )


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

    Raises:
        ValueError: duration_s ≤ 0, an unknown condition or hand.
    """
    if duration_s <= 0:
        raise ValueError(f"duration_s must be > 0, got {duration_s}")
    severity = 0.0 if condition == HEALTHY else float(severity)
    subject = make_subject(seed, index)
    if hand is not None:
        if hand not in ("left", "right"):
            raise ValueError(f"hand must be 'left' or 'right', got {hand!r}")
        subject = replace(subject, hand=hand)
    plan = movement_plan(subject, condition, severity)
    # Each (condition, severity, take) gets its own noise, reproducibly.
    tag = zlib.crc32(f"{condition}:{severity:g}:{take}".encode())
    rng = np.random.default_rng([seed, index, 2, tag])
    times, channels, finger, knots = drive_angles(plan, duration_s, rng)
    body, hand_pts = forward_kinematics(channels, finger, subject.scale, subject.hand_scale)
    if subject.hand == "left":
        body, hand_pts = mirror(body, hand_pts)
    T = len(times)
    box_world, box_truth = synthetic_box(hand_pts, times, knots)
    body = body + rng.normal(0.0, 0.002, body.shape)
    hand_pts = hand_pts + rng.normal(0.0, 0.0004, hand_pts.shape)
    hand_pts[:, 0] = body[:, BODY_INDEX[f"{subject.hand}_wrist"]]  # wrist on the body wrist
    pitch = float(rng.uniform(15.0, 35.0))
    R = camera_to_world(pitch)
    body_cam, hand_cam = body @ R, hand_pts @ R  # camera = R.T @ world, row-vector form
    body_img = project_to_image((body - CAMERA_POSITION) @ R)
    hand_img = project_to_image((hand_pts - CAMERA_POSITION) @ R)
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
    box_px = project_to_image((box_world - CAMERA_POSITION) @ R)
    truth = movement_truth(knots, duration_s) | {"box": box_truth}
    rec_id = f"{subject.subject_id}_{condition}_s{_sev_tag(severity)}"
    if take:
        rec_id += f"_t{take}"
    return SyntheticRecording(
        subject,
        rec_id,
        condition,
        severity,
        seed,
        pose,
        angles,
        pitch,
        channels,
        finger,
        truth,
        box_px,
    )
