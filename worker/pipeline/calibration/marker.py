"""Marker calibration: a printed ArUco marker on the table (or on the box front) gives the camera
pitch and roll directly.

The marker is found with OpenCV's ``cv2.aruco`` (in opencv-python-headless), on the frame as is
and, for small markers, upscaled. The camera is static, so the marker's corners are pooled over
every frame it was found in (per-corner median) and one planar PnP (IPPE, both solutions
checked) gives the marker plane's normal in camera axes (OpenCV: x right, y down, z forward).
A marker lying on the table has that normal = world "up"; one stuck upright on the box front
has it horizontal, towards the camera, with its own "up" edge = world up. Pitch and roll are
read off in the ``camera.camera_to_world`` convention.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from worker.pipeline.calibration.normals import pitch_roll_from_up
from worker.pipeline.camera import DEFAULT_HFOV_DEG, focal_from_hfov, intrinsics
from worker.pipeline.errors import CalibrationError

log = logging.getLogger(__name__)

Placement = Literal["table", "front"]


@dataclass(frozen=True)
class MarkerParams:
    """Marker detection and pose settings.

    Attributes:
        dictionary: ``cv2.aruco`` dictionary name, e.g. "DICT_ARUCO_MIP_36h12", "DICT_4X4_50",
            "DICT_APRILTAG_36h11".
        marker_id: only this id counts (None = any marker of the dictionary).
        placement: "table" (lying flat) or "front" (upright on the box's front face).
        upscales: scales tried in turn until the marker is found (small markers need 3×).
        max_side_px: an upscaled frame is never larger than this.
        focal_px: focal length if known; else from ``hfov_prior_deg``.
        hfov_prior_deg: assumed horizontal field of view.
        pitch_range_deg: camera pitches considered possible (to pick between the two poses a
            small planar marker allows).
    """

    dictionary: str = "DICT_ARUCO_MIP_36h12"
    marker_id: int | None = None
    placement: Placement = "table"
    upscales: tuple[float, ...] = (3.0, 1.0)
    max_side_px: int = 2400
    focal_px: float | None = None
    hfov_prior_deg: float = DEFAULT_HFOV_DEG
    pitch_range_deg: tuple[float, float] = (-15.0, 89.0)


@dataclass(frozen=True)
class MarkerResult:
    """Pitch and roll from a marker and the evidence behind them."""

    pitch_deg: float
    roll_deg: float
    frames_found: list[int]
    frames_searched: int
    corners_px: np.ndarray  # (4, 2) pooled corners, ArUco order (TL, TR, BR, BL)
    marker_id: int
    focal_px: float
    reprojection_px: float
    ambiguity: float  # best / second-best PnP reprojection error ratio (near 1 = ambiguous)
    frame_pitches_deg: list[float]  # the pitch from each frame alone (a real marker: steady)


def _detector(params: MarkerParams) -> cv2.aruco.ArucoDetector:
    try:
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, params.dictionary))
    except AttributeError:
        raise CalibrationError(f"Unknown marker dictionary {params.dictionary!r}.") from None
    det = cv2.aruco.DetectorParameters()
    det.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX  # the pose needs sub-pixel corners
    return cv2.aruco.ArucoDetector(dictionary, det)


def detect_marker(
    rgb: np.ndarray, params: MarkerParams, detector: cv2.aruco.ArucoDetector | None = None
) -> tuple[int, np.ndarray] | None:
    """Find the marker in one frame.

    Args:
        rgb: (H, W, 3) uint8.
        params: dictionary, id and upscales.

    Returns:
        (id, corners (4, 2) pixels of the original frame, ArUco order) or None.
    """
    detector = detector or _detector(params)
    gray = cv2.cvtColor(np.asarray(rgb), cv2.COLOR_RGB2GRAY)
    h, w = gray.shape
    for s in params.upscales:
        if s != 1.0 and max(h, w) * s > params.max_side_px:
            continue
        img = (
            gray if s == 1.0 else cv2.resize(gray, None, fx=s, fy=s, interpolation=cv2.INTER_CUBIC)
        )
        corners, ids, _ = detector.detectMarkers(img)
        if ids is None:
            continue
        for c, i in zip(corners, ids.ravel(), strict=True):
            if params.marker_id is None or int(i) == params.marker_id:
                # Corners are at pixel centres: map back from the scaled grid.
                pts = (c.reshape(4, 2) + 0.5) / s - 0.5
                return int(i), pts.astype(float)
    return None


def _align(ref: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Cyclically shift ``pts`` (4, 2) so that its corners best match ``ref``'s."""
    shifts = [np.roll(pts, k, axis=0) for k in range(4)]
    return min(shifts, key=lambda p: float(np.linalg.norm(p - ref)))


def _up_table(rot: np.ndarray) -> np.ndarray:
    return rot[:, 2]  # the marker's normal, out of its face


def _up_front(rot: np.ndarray) -> np.ndarray:
    return rot[:, 1]  # ArUco's marker y axis points to its top edge


_UP_FROM_POSE: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "table": _up_table,
    "front": _up_front,
}


def marker_calibration(
    frames: Sequence[tuple[int, np.ndarray]], params: MarkerParams | None = None
) -> MarkerResult:
    """Camera pitch and roll from a marker seen in some of ``frames``.

    Args:
        frames: (frame index, (H, W, 3) uint8 RGB) pairs from one static camera.
        params: detection and pose settings.

    Returns:
        MarkerResult (degrees; pitch positive = looking down).

    Raises:
        CalibrationError: the marker is found in no frame.
    """
    params = params or MarkerParams()
    if params.placement not in _UP_FROM_POSE:
        raise CalibrationError(f"Unknown marker placement {params.placement!r}.")
    detector = _detector(params)
    found: list[tuple[int, int, np.ndarray]] = []
    size: tuple[int, int] | None = None
    for index, rgb in frames:
        size = (rgb.shape[1], rgb.shape[0])
        hit = detect_marker(rgb, params, detector)
        if hit is not None:
            found.append((index, hit[0], hit[1]))
    if not found or size is None:
        raise CalibrationError(
            f"No {params.dictionary} marker was found in the video. Check that the printed "
            "marker is flat, lit and in view, or calibrate from the box instead."
        )
    ids = [i for _, i, _ in found]
    marker_id = max(set(ids), key=ids.count)
    ref = next(c for _, i, c in found if i == marker_id)
    same = [(k, _align(ref, c)) for k, i, c in found if i == marker_id]
    pooled = np.median(np.stack([c for _, c in same]), axis=0)
    w, _ = size
    focal = params.focal_px or focal_from_hfov(w, params.hfov_prior_deg)
    K = intrinsics(focal, size)
    pitch, roll, best_err, ambiguity = _marker_pose(pooled, K, params)
    # The camera is static: a real marker gives the same pose in every frame, a pattern that
    # only looks like one (a sleeve, a keyboard) does not.
    per_frame = [_marker_pose(c, K, params)[0] for _, c in same]
    log.debug("marker %d in %d/%d frames: pitch %.2f roll %.2f (ambiguity %.2f)", marker_id,
              len(found), len(frames), pitch, roll, ambiguity)  # fmt: skip
    return MarkerResult(
        pitch_deg=pitch,
        roll_deg=roll,
        frames_found=[k for k, _ in same],
        frames_searched=len(frames),
        corners_px=pooled,
        marker_id=marker_id,
        focal_px=float(focal),
        reprojection_px=best_err,
        ambiguity=ambiguity,
        frame_pitches_deg=per_frame,
    )


def _marker_pose(
    corners: np.ndarray, K: np.ndarray, params: MarkerParams
) -> tuple[float, float, float, float]:
    """(pitch, roll, reprojection error px, ambiguity) of one marker outline (4, 2) pixels.

    Raises:
        CalibrationError: no pose.
    """
    half = 0.5
    obj = np.array([[-half, half, 0], [half, half, 0], [half, -half, 0], [-half, -half, 0]], float)
    n, rvecs, _, errs = cv2.solvePnPGeneric(
        obj, np.asarray(corners, np.float64), K, np.zeros(4), flags=cv2.SOLVEPNP_IPPE_SQUARE
    )
    if n == 0:
        raise CalibrationError("The marker's pose could not be computed.")
    errors = np.asarray(errs, float).ravel()
    # A small planar target has two poses that fit almost equally well (IPPE returns both).
    # Keep those that put the camera where it can be (looking down by pitch_range_deg), then
    # take the better fit.
    poses = []
    for i in np.argsort(errors):
        rot, _ = cv2.Rodrigues(rvecs[int(i)])
        up = _UP_FROM_POSE[params.placement](rot)
        if params.placement == "table" and up[2] > 0:
            up = -up  # the visible face of a marker points back towards the camera
        pitch, roll = pitch_roll_from_up(up)
        lo, hi = params.pitch_range_deg
        poses.append((lo <= pitch <= hi, float(errors[int(i)]), pitch, roll))
    plausible = [p for p in poses if p[0]] or poses
    _, best_err, pitch, roll = plausible[0]
    others = [p[1] for p in poses if p[1] != best_err]
    ambiguity = best_err / others[0] if others and others[0] > 0 else 0.0
    return pitch, roll, best_err, ambiguity
