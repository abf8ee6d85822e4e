"""The signals the phase code reads: the tested hand's path, its grip aperture, the sideways
coordinate across the box, and whether the camera moved.

Axes (``worker.pipeline.camera``): world x right in the image, y down along gravity when the
calibration was applied (camera axes otherwise), z away from the camera; metres. The patient
faces the camera, so the tested hand's own compartment is on its side of the image (a right
hand starts at -x) and each transport moves it across the partition, towards +x for a right
hand and -x for a left one. ``lateral`` is signed so that a transport always increases it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from worker.pipeline.kinematics import align_to_gravity
from worker.pipeline.pose.base import BODY_INDEX, HAND_JOINTS, Hand, PoseSequence

_H = {name: i for i, name in enumerate(HAND_JOINTS)}
PALM = [_H[n] for n in ("wrist", "index_mcp", "middle_mcp", "ring_mcp", "little_mcp")]


@dataclass(frozen=True)
class HandTrack:
    """The tested hand over time, gaps filled, for the phase code.

    Attributes:
        times_s: (T,) seconds, increasing.
        position: (T, 3) metres, the palm centre (world frame); linearly interpolated where
            untracked.
        aperture: (T,) thumb-tip to index-tip distance over the wrist to middle-MCP length
            (dimensionless: ~1 open, ~0.4 closed on a block); interpolated; all NaN when the
            hand's fingers were never seen.
        tracked: (T,) bool, the position was measured (not interpolated) at that frame.
        hand: the tested hand (which way is "across").
    """

    times_s: np.ndarray
    position: np.ndarray
    aperture: np.ndarray
    tracked: np.ndarray
    hand: Hand

    @property
    def lateral(self) -> np.ndarray:
        """(T,) metres along x, signed so that a transport increases it."""
        return self.position[:, 0] * (1.0 if self.hand == "right" else -1.0)


def lowest_point(pose: PoseSequence, pitch_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """(T,) world y (metres, down) of the tested hand's lowest keypoint (gap-filled)."""
    hand = align_to_gravity(pose.hand_world, float(pitch_deg), float(roll_deg))
    seen = np.isfinite(hand[..., 1]).any(axis=1)
    y = np.full(len(hand), np.nan)
    if seen.any():
        y[seen] = np.nanmax(hand[seen][..., 1], axis=1)
    return fill_gaps(np.asarray(pose.times_s, dtype=float), y)


def fill_gaps(times: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Linear interpolation over NaN rows of ``values`` (T,) or (T, D); all-NaN stays NaN."""
    out = np.array(values, dtype=float, copy=True)
    flat = out.reshape(len(out), -1)
    for col in range(flat.shape[1]):
        ok = np.isfinite(flat[:, col])
        if ok.any() and not ok.all():
            flat[~ok, col] = np.interp(times[~ok], times[ok], flat[ok, col])
    return flat.reshape(out.shape)


def hand_track(
    pose: PoseSequence, pitch_deg: float | None = None, roll_deg: float = 0.0
) -> HandTrack:
    """The tested hand's palm centre and grip aperture in the world frame.

    Args:
        pose: camera-frame poses (the hand's wrist sits on the body's wrist).
        pitch_deg, roll_deg: the calibration applied; None = camera axes (uncalibrated).

    Returns:
        HandTrack. Where the hand model lost the hand but the body's wrist was seen, the palm
        centre is the wrist plus the median wrist-to-palm offset.
    """
    pitch = 0.0 if pitch_deg is None else float(pitch_deg)
    roll = 0.0 if pitch_deg is None else float(roll_deg)
    hand = align_to_gravity(pose.hand_world, pitch, roll)
    wrist = align_to_gravity(pose.body_world[:, BODY_INDEX[f"{pose.hand}_wrist"]], pitch, roll)
    with np.errstate(invalid="ignore"):
        palm = hand[:, PALM].mean(axis=1)
    seen = np.isfinite(palm).all(axis=1)
    offset = np.nanmedian(palm[seen] - wrist[seen], axis=0) if seen.any() else np.zeros(3)
    position = np.where(seen[:, None], palm, wrist + offset)
    tracked = np.isfinite(position).all(axis=1)
    span = np.linalg.norm(hand[:, _H["middle_mcp"]] - hand[:, _H["wrist"]], axis=1)
    pinch = np.linalg.norm(hand[:, _H["thumb_tip"]] - hand[:, _H["index_tip"]], axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        aperture = np.where(span > 1e-6, pinch / span, np.nan)
    times = np.asarray(pose.times_s, dtype=float)
    return HandTrack(
        times_s=times,
        position=fill_gaps(times, position),
        aperture=fill_gaps(times, aperture),
        tracked=tracked,
        hand=pose.hand,
    )


def uniform(track: HandTrack) -> HandTrack:
    """``track`` on an evenly spaced time grid at its median rate (linear interpolation), when
    its time steps vary by more than 10 % or repeat (other cameras' logs); else unchanged."""
    t = track.times_s
    steps = np.diff(t)
    if len(t) < 3 or (
        steps.min() > 0.9 * np.median(steps) and steps.max() < 1.1 * np.median(steps)
    ):
        return track
    order = np.argsort(t, kind="stable")
    t, keep = t[order], np.r_[True, np.diff(t[order]) > 0]
    t = t[keep]
    fs = sampling_rate(t)
    grid = t[0] + np.arange(int((t[-1] - t[0]) * fs) + 1) / fs

    def on_grid(x: np.ndarray) -> np.ndarray:
        x = x[order][keep]
        if x.ndim == 1:
            return np.interp(grid, t, x)
        return np.stack([np.interp(grid, t, col) for col in x.T], axis=1)

    tracked = np.interp(grid, t, track.tracked[order][keep].astype(float)) > 0.5
    return HandTrack(grid, on_grid(track.position), on_grid(track.aperture), tracked, track.hand)


def lowpass(values: np.ndarray, fs: float, cutoff_hz: float) -> np.ndarray:
    """Zero-phase 2nd-order Butterworth low-pass along axis 0 (unchanged when too short or
    the cut-off is at or above Nyquist)."""
    from scipy.signal import butter, filtfilt

    values = np.asarray(values, dtype=float)
    if len(values) < 10 or cutoff_hz >= 0.95 * fs / 2 or not np.isfinite(values).all():
        return values
    b, a = butter(2, cutoff_hz / (fs / 2))
    return np.asarray(filtfilt(b, a, values, axis=0))


def sampling_rate(times: np.ndarray) -> float:
    """Frames per second from the median time step (22.0 for a single frame)."""
    if len(times) < 2:
        return 22.0
    return float(1.0 / np.median(np.diff(times)))


CAMERA_MOVED = "The camera seems to have moved"


def camera_motion(pose: PoseSequence, max_shift: float = 0.5) -> str | None:
    """A warning when the seated patient's shoulders drift across the image as a whole.

    A seated patient leans a little to reach, but their shoulder midpoint stays within a
    fraction of a shoulder width in a still camera's image; a hand-held or bumped camera moves
    every point. Measured as the 5-95 % range of the shoulder midpoint in pixels over the
    median shoulder width in pixels.

    Args:
        pose: the recording's poses; max_shift: allowed range in shoulder widths.
    """
    left = pose.body_image[:, BODY_INDEX["left_shoulder"]]
    right = pose.body_image[:, BODY_INDEX["right_shoulder"]]
    ok = np.isfinite(left).all(axis=1) & np.isfinite(right).all(axis=1)
    if ok.sum() < 10:
        return None
    width = float(np.median(np.linalg.norm(left[ok] - right[ok], axis=1)))
    mid = 0.5 * (left[ok] + right[ok])
    spread = np.percentile(mid, 95, axis=0) - np.percentile(mid, 5, axis=0)
    shift = float(np.linalg.norm(spread)) / max(width, 1e-6)
    if shift <= max_shift:
        return None
    return (
        f"{CAMERA_MOVED}: the patient's shoulders moved {shift:.1f} shoulder widths across the "
        "image. Cycle times still hold; hand paths and the block count may not."
    )


@dataclass(frozen=True)
class Partition:
    """The box's partition as seen in the image (from the calibration's top-rim corners).

    Attributes:
        a_px, b_px: (2,) the partition's ends on the rim, pixels.
        px_per_m: image scale at the box (the rim's long sides are 53.7 cm).
        top_px: (2,) the partition's top, pixels (15.2 cm above the floor, 6.7 cm above the rim).
    """

    a_px: np.ndarray
    b_px: np.ndarray
    px_per_m: float
    top_px: np.ndarray


BOX_LENGTH_M = 0.537
PARTITION_ABOVE_RIM_M = 0.152 - 0.085


def partition_from_corners(corners_px: object) -> Partition | None:
    """The partition of a box whose top rim is four image corners (any order), or None.

    The partition joins the midpoints of the two long rim edges; image "up" stands for
    vertical (a fair approximation for a camera facing the patient).
    """
    try:
        pts = np.asarray(corners_px, dtype=float).reshape(4, 2)
    except (TypeError, ValueError):
        return None
    if not np.isfinite(pts).all():
        return None
    centre = pts.mean(axis=0)
    order = np.argsort(np.arctan2(pts[:, 1] - centre[1], pts[:, 0] - centre[0]))
    pts = pts[order]
    edges = [(pts[i], pts[(i + 1) % 4]) for i in range(4)]
    lengths = [float(np.linalg.norm(q - p)) for p, q in edges]
    first = 0 if lengths[0] + lengths[2] >= lengths[1] + lengths[3] else 1
    long_edges = [edges[first], edges[first + 2]]
    long_px = 0.5 * (lengths[first] + lengths[first + 2])
    if long_px < 10:
        return None
    a, b = (0.5 * (p + q) for p, q in long_edges)
    px_per_m = long_px / BOX_LENGTH_M
    top = 0.5 * (a + b) - np.array([0.0, PARTITION_ABOVE_RIM_M * px_per_m])
    return Partition(a, b, px_per_m, top)


def image_lateral(points_px: np.ndarray, part: Partition, hand: Hand) -> np.ndarray:
    """Signed distance (T,) metres of image points (T, 2) from the partition line, positive on
    the far side (the side a transport moves to: image right for a right hand)."""
    d = part.b_px - part.a_px
    normal = np.array([d[1], -d[0]]) / max(float(np.linalg.norm(d)), 1e-9)
    if normal[0] < 0:
        normal = -normal  # now points to image right
    sign = 1.0 if hand == "right" else -1.0
    return sign * ((points_px - part.a_px) @ normal) / part.px_per_m
