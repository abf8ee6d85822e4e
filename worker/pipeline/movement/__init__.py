"""Movement beyond posture: transfer cycles, their phases, the block count and smoothness.

``analyse(track)`` segments the tested hand's path (``signals.HandTrack``) into Box and Block
Test cycles (``phases``) and measures each: phase durations, peak hand speed, path length,
clearance over the partition (when the calibration located the box) and smoothness (SPARC and
log dimensionless jerk, ``smoothness``). ``transports`` is the video's estimate of the blocks
moved. ``analyse_pose`` starts from a PoseSequence and its calibration; ``write_movement``
writes movement.json into an analysis folder. Bad input never raises: it gives transports 0
and a plain-language ``reason``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from worker.pipeline.movement import phases as ph
from worker.pipeline.movement.phases import PHASES, PhaseParams
from worker.pipeline.movement.signals import (
    HandTrack,
    Partition,
    camera_motion,
    fill_gaps,
    hand_track,
    image_lateral,
    lowest_point,
    lowpass,
    partition_from_corners,
    sampling_rate,
    uniform,
)
from worker.pipeline.movement.smoothness import log_dimensionless_jerk, sparc

SCHEMA = "bbt-movement/1"
MOVEMENT_JSON = "movement.json"
BOUNDARIES = ("start_s", "grasp_start_s", "grasp_end_s", "release_start_s", "release_end_s",
              "end_s")  # fmt: skip

__all__ = ["BOUNDARIES", "MOVEMENT_JSON", "PHASES", "HandTrack", "MovementResult",
           "PhaseParams", "analyse", "analyse_pose", "hand_track", "read_movement",
           "write_movement"]  # fmt: skip


@dataclass(frozen=True)
class MovementResult:
    """The movement analysis of one recording.

    Attributes:
        transports: completed transports (the block count estimate); 0 with ``reason`` when
            no cycle was found.
        cycles: one dict per attempt (``as_dict`` lists the keys), time order.
        method: "aperture" (grasp/release from the fingers), "speed" (fallback) or "none".
        reason: why nothing was counted ("" when something was).
        warnings: e.g. the camera moved.
        partition: "box" when the calibration located the box (clearance and each cycle's
            ``crossed_partition`` then refer to it), else "midline"; transports are counted
            from the hand's own sideways range either way.
    """

    transports: int
    cycles: list[dict[str, Any]]
    method: str
    reason: str = ""
    warnings: list[str] = field(default_factory=list)
    partition: str = "midline"

    def as_dict(self) -> dict[str, Any]:
        done = [c for c in self.cycles if c["completed"]]

        def med(key: str) -> float | None:
            vals = [c[key] for c in done if c[key] is not None and math.isfinite(c[key])]
            return round(float(np.median(vals)), 3) if vals else None

        return {
            "schema": SCHEMA,
            "transports": self.transports,
            "attempts": len(self.cycles),
            "reason": self.reason,
            "method": self.method,
            "partition": self.partition,
            "camera_moving": any(w.startswith("The camera") for w in self.warnings),
            "warnings": list(self.warnings),
            "median": {k: med(k) for k in ("duration_s", "peak_speed_m_s", "sparc", "ldlj")},
            "units": {
                "times": "s",
                "speed": "m/s",
                "length": "m",
                "sparc": "dimensionless, <= 0, closer to 0 = smoother",
                "ldlj": "dimensionless, closer to 0 = smoother",
            },
            "cycles": self.cycles,
        }


def _crossed(lateral: np.ndarray, x: ph.Attempt) -> bool:
    """Closed on the near side of the partition and opened beyond it."""
    opened = lateral[x.release_i[0] : x.release_i[1] + 1]
    return bool(lateral[x.grasp_i[1]] < 0 < opened.max())


def _nothing(reason: str, warnings: list[str] | None = None) -> MovementResult:
    return MovementResult(0, [], "none", reason, warnings or [])


OVER_PARTITION_M = 0.03
PARTITION_HEIGHT_M = 0.152  # above the box floor (Mathiowetz 1985)
PALM_ABOVE_FLOOR_M = 0.02  # palm centre above the floor when closing on a block


def _cycle(
    n: int, bounds: tuple[float, ...], cut: bool, attempt: ph.Attempt, track: HandTrack,
    pos: np.ndarray, vel: np.ndarray, clearance: np.ndarray | None,
    partition: np.ndarray | None,
) -> dict[str, Any]:  # fmt: skip
    t = track.times_s
    fs = sampling_rate(t)
    i0, i1 = int(np.searchsorted(t, bounds[0])), int(np.searchsorted(t, bounds[-1]))
    i1 = max(i1, i0 + 1)
    speed = np.linalg.norm(vel[i0 : i1 + 1], axis=1)
    clear = None
    if clearance is not None and partition is not None:
        # the hand's lowest point while it is over the partition (within 3 cm of it)
        g, r = attempt.grasp_i[1], attempt.release_i[1]
        over = np.abs(partition[g : r + 1]) <= OVER_PARTITION_M
        heights = clearance[g : r + 1][over]
        clear = float(np.nanmin(heights)) if np.isfinite(heights).any() else None
    return {
        "index": n,
        **{k: round(b, 3) for k, b in zip(BOUNDARIES, bounds, strict=True)},
        "completed": attempt.completed,
        "cut": cut,
        "duration_s": round(bounds[-1] - bounds[0], 3),
        "phases_s": {p: round(bounds[j + 1] - bounds[j], 3) for j, p in enumerate(PHASES)},
        "peak_speed_m_s": round(float(speed.max()), 3),
        "path_length_m": round(
            float(np.linalg.norm(np.diff(pos[i0 : i1 + 1], axis=0), axis=1).sum()), 3
        ),
        "clearance_m": None if clear is None else round(clear, 3),
        "crossed_partition": None if partition is None else _crossed(partition, attempt),
        "sparc": round(sparc(speed, fs), 3),
        "ldlj": round(log_dimensionless_jerk(vel[i0 : i1 + 1], fs), 3),
        "tracked_fraction": round(float(track.tracked[i0 : i1 + 1].mean()), 3),
    }


def analyse(
    track: HandTrack,
    params: PhaseParams | None = None,
    partition_lateral: np.ndarray | None = None,
    clearance: np.ndarray | None = None,
    warnings: list[str] | None = None,
) -> MovementResult:
    """Cycles, phases and the block count of one recording.

    Args:
        track: the tested hand (``signals.hand_track``; or built from other keypoints, e.g.
            2D ones scaled to metres).
        params: thresholds.
        partition_lateral: (T,) metres from the box's partition (positive = far side), when
            the calibration located the box: places the clearance and ``crossed_partition``.
        clearance: (T,) world y (metres, down) of the hand's lowest point, when the box is
            known and gravity too: each cycle's clearance is its height above the partition's
            top while over the partition, the top 15.2 cm above the box floor, the floor 2 cm
            below the palm where the hand closes on blocks (median over transports).
        warnings: passed through (e.g. camera motion).

    Returns:
        MovementResult; transports 0 with a reason when nothing countable was found.
    """
    p = params or PhaseParams()
    warnings = list(warnings or [])
    if len(track.times_s) < 10 or track.tracked.mean() < 0.2:
        return _nothing(f"The {track.hand} hand was tracked in too few frames to find cycles.",
                        warnings)  # fmt: skip
    if partition_lateral is None and clearance is None:
        track = uniform(track)
    t = np.asarray(track.times_s, dtype=float)
    fs = sampling_rate(t)
    pos = lowpass(track.position, fs, p.position_hz)
    vel = np.gradient(pos, t, axis=0)
    v = np.linalg.norm(vel, axis=1)
    # Counting and cycles use the hand's own sideways range: the box's partition is a line in
    # the image, where height and depth mix (parallax), so it only places the clearance and a
    # per-cycle "crossed_partition" check.
    lateral = track.lateral
    spread = float(np.subtract(*np.percentile(track.position, [95, 5], axis=0)).max())
    if spread < p.min_motion_m:
        return _nothing(f"The {track.hand} hand hardly moved ({100 * spread:.0f} cm): no "
                        "transfer to count.", warnings)  # fmt: skip
    a = lowpass(track.aperture, fs, p.aperture_hz) if np.isfinite(track.aperture).all() else None
    events = ph.grip_events(t, a, p) if a is not None else None
    attempts = ph.grip_attempts(events, lateral, p, pos, t) if events else []
    method = "aperture"
    if not any(x.completed for x in attempts):
        # The fingers gave no transport (unreadable, or closings that carried nothing across):
        # the hand's path decides, when it shows one.
        by_speed = ph.speed_attempts(t, v, lateral, p)
        if by_speed or not attempts:
            method, attempts = "speed", by_speed
    if not attempts:
        return _nothing("No grasp followed by a release was found: less than one transfer.",
                        warnings)  # fmt: skip
    bounds = ph.cycle_bounds(t, v, lateral, attempts, p)
    height = None
    if clearance is not None and partition_lateral is not None:
        grasps = [x.grasp_i[1] for x in attempts if x.completed] or [x.grasp_i[1] for x in attempts]
        floor = float(np.median(pos[grasps, 1])) + PALM_ABOVE_FLOOR_M
        height = (floor - PARTITION_HEIGHT_M) - clearance  # y is down
    cycles = [
        _cycle(n, b, cut, x, track, pos, vel, height, partition_lateral)
        for n, ((b, cut), x) in enumerate(zip(bounds, attempts, strict=True))
    ]
    transports = sum(c["completed"] for c in cycles)
    reason = (
        ""
        if transports
        else (f"{len(cycles)} grasp(s) found, but no block was carried across the partition.")
    )
    return MovementResult(transports, cycles, method, reason, warnings,
                          "box" if partition_lateral is not None else "midline")  # fmt: skip


def analyse_pose(
    pose: Any, pitch_deg: float | None = None, roll_deg: float = 0.0,
    details: dict[str, Any] | None = None, params: PhaseParams | None = None,
) -> MovementResult:  # fmt: skip
    """``analyse`` on a PoseSequence (camera frame) and its applied calibration.

    Args:
        pose: ``pose.base.PoseSequence``.
        pitch_deg, roll_deg: the calibration applied (None = uncalibrated).
        details: ``Calibration.details``; its ``box_corners_px`` (the box's top rim, image
            pixels) places the partition.
    """
    from worker.pipeline.result_warnings import wrong_hand_suspected

    warnings = [w for w in (camera_motion(pose),) if w]
    track = hand_track(pose, pitch_deg, roll_deg)
    part: Partition | None = partition_from_corners((details or {}).get("box_corners_px"))
    lateral = clearance = None
    if part is not None:
        img = pose.hand_image
        seen = np.isfinite(img[..., 0]).any(axis=1) if len(img) else np.zeros(0, bool)
        if seen.any():
            centre = np.full((len(img), 2), np.nan)
            centre[seen] = np.nanmean(img[seen][:, [0, 5, 9, 13, 17]], axis=1)
            lateral = image_lateral(fill_gaps(track.times_s, centre), part, pose.hand)
            if pitch_deg is not None:  # heights need gravity
                clearance = lowest_point(pose, pitch_deg, roll_deg)
    result = analyse(track, params, lateral, clearance, warnings)
    if result.transports == 0 and (wrong := wrong_hand_suspected(pose)):
        return _nothing(f"{result.reason} {wrong}".strip(), warnings)
    return result


def write_movement(folder: str | Path, result: MovementResult) -> Path:
    """Write ``result`` as the analysis folder's movement.json (strict JSON)."""
    from worker.pipeline.artifacts import finite_json

    out = Path(folder) / MOVEMENT_JSON
    out.write_text(json.dumps(finite_json(result.as_dict()), indent=1, allow_nan=False))
    return out


def read_movement(folder: str | Path) -> dict[str, Any]:
    """movement.json of an analysis folder (``MovementResult.as_dict``)."""
    data: dict[str, Any] = json.loads((Path(folder) / MOVEMENT_JSON).read_text())
    return data


def write_safely(folder: str | Path, pose: Any, angles: Any, details: dict[str, Any]) -> None:
    """Analyse and write movement.json for ``write_analysis``; never raises, so a movement
    bug cannot fail an analysis (the file then says what went wrong).

    Args:
        folder: the analysis folder; pose: its PoseSequence; angles: its ``kinematics.Angles``
        (the calibration applied); details: ``Calibration.details``.
    """
    import logging

    try:
        pitch = angles.pitch_deg if angles.calibrated else None
        result = analyse_pose(pose, pitch, angles.roll_deg, details)
    except Exception:
        logging.getLogger(__name__).exception("movement analysis failed")
        result = _nothing("The movement analysis failed on this recording (a software error).")
    try:
        write_movement(folder, result)
    except OSError:
        logging.getLogger(__name__).exception("could not write %s", MOVEMENT_JSON)
