"""Manual calibration: the four top-rim corners of the box clicked on one frame -> pitch, roll.

The rim is a horizontal 53.7 × 25.4 cm rectangle. Clicks are refused, with what is wrong and
the order to click in (``CLICK_ORDER``), unless they form a plausible rim: convex, near the
box's aspect once the perspective is undone, a small residual after the fit, and a camera pose
a BBT recording uses (the rim lying flat below the camera, nearly level).

Its image gives the rim plane's homography; with the principal point at the image centre the
focal length follows from the two orthogonality constraints of a rectangle (Zhang 2000) when it
is not given, and a planar PnP (IPPE) gives the plane's normal, i.e. world "up", in camera axes
(OpenCV: x right, y down, z forward). Pitch and roll are then read off in the
``camera.camera_to_world`` convention.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import cv2
import numpy as np

from worker.pipeline.calibration.automatic import plausible
from worker.pipeline.calibration.box import BOX_LENGTH_M, BOX_WIDTH_M
from worker.pipeline.calibration.normals import pitch_roll_from_up
from worker.pipeline.camera import DEFAULT_HFOV_DEG, focal_from_hfov, intrinsics
from worker.pipeline.errors import CalibrationError

log = logging.getLogger(__name__)

# The rim in its own plane: x along the box's length, y away from the camera, z = up.
RIM_OBJECT = np.array(
    [[-BOX_LENGTH_M / 2, -BOX_WIDTH_M / 2, 0.0], [BOX_LENGTH_M / 2, -BOX_WIDTH_M / 2, 0.0],
     [BOX_LENGTH_M / 2, BOX_WIDTH_M / 2, 0.0], [-BOX_LENGTH_M / 2, BOX_WIDTH_M / 2, 0.0]]
)  # fmt: skip


CLICK_ORDER = (
    "front-left, front-right, back-right, back-left (the front is the long edge nearest the camera)"
)
RIM_ASPECT = BOX_LENGTH_M / BOX_WIDTH_M


@dataclass(frozen=True)
class CornersParams:
    """Manual-corner calibration settings.

    Attributes:
        hfov_prior_deg: field of view used when the focal length can't be recovered.
        hfov_range_deg: a recovered focal outside this field-of-view range is not trusted.
        aspect_range: the rim's length / depth once the perspective is undone must fall here
            (the box: 2.11; clicks are a few pixels off and the focal may be a guess).
        max_residual_frac: the fitted rim's mean reprojection error, as a fraction of the
            clicked outline's size, above which the clicks are not one rectangle.
    """

    hfov_prior_deg: float = DEFAULT_HFOV_DEG
    hfov_range_deg: tuple[float, float] = (35.0, 100.0)
    aspect_range: tuple[float, float] = (1.5, 3.0)
    max_residual_frac: float = 0.03


@dataclass(frozen=True)
class CornersResult:
    """Pitch and roll from the rim, with the focal length used and where it came from."""

    pitch_deg: float
    roll_deg: float
    focal_px: float
    focal_source: str  # "given", "rectangle" or "prior"
    corners_px: np.ndarray  # (4, 2) in front-left, front-right, back-right, back-left order
    reprojection_px: float
    aspect: float  # length / depth of the clicked rim once the perspective is undone


def is_convex(quad: np.ndarray) -> bool:
    """Whether an ordered quadrilateral (4, 2) is convex (every turn the same way)."""
    q = np.asarray(quad, float)
    edges = np.roll(q, -1, axis=0) - q
    turns = np.cross(edges, np.roll(edges, -1, axis=0))
    return bool((turns > 0).all() or (turns < 0).all())


def rectified_aspect(quad: np.ndarray, K: np.ndarray) -> float:
    """Length / depth of the rectangle whose image is ``quad`` (4, 2 ordered FL, FR, BR, BL).

    With H mapping the unit square to the image, H = K [a r1, b r2, t] for a rectangle of sides
    a × b, so a / b = ‖K⁻¹ h1‖ / ‖K⁻¹ h2‖.
    """
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    H, _ = cv2.findHomography(square, np.asarray(quad, float))
    if H is None:
        return float("nan")
    m = np.linalg.solve(K, H)
    depth = max(float(np.linalg.norm(m[:, 1])), 1e-12)
    return float(np.linalg.norm(m[:, 0])) / depth


def order_corners(corners_px: np.ndarray) -> np.ndarray:
    """Put four rim corners (4, 2) in any order into front-left, front-right, back-right, back-left.

    The front edge is the long edge lower in the image (the box is seen from its front).
    """
    pts = np.asarray(corners_px, float).reshape(-1, 2)
    if pts.shape != (4, 2) or not np.isfinite(pts).all():
        raise CalibrationError("Give exactly four box corners as x,y pixel pairs.")
    if min(np.linalg.norm(pts[i] - pts[j]) for i in range(4) for j in range(i)) < 2.0:
        raise CalibrationError("The four corners do not outline the box; click them again.")
    c = pts.mean(axis=0)
    ring = pts[np.argsort(np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0]))]  # clockwise on screen
    lengths = np.linalg.norm(np.roll(ring, -1, axis=0) - ring, axis=1)
    start = 0 if lengths[0] + lengths[2] >= lengths[1] + lengths[3] else 1
    long_edges = [(start, (start + 1) % 4), ((start + 2) % 4, (start + 3) % 4)]
    front = max(long_edges, key=lambda e: ring[list(e), 1].mean())
    a, b = ring[front[0]], ring[front[1]]
    fl, fr = (a, b) if a[0] <= b[0] else (b, a)
    rest = [p for p in ring if not (np.array_equal(p, a) or np.array_equal(p, b))]
    br = min(rest, key=lambda p: float(np.linalg.norm(p - fr)))
    bl = max(rest, key=lambda p: float(np.linalg.norm(p - fr)))
    quad = np.array([fl, fr, br, bl])
    area = 0.5 * float(np.cross(quad[1] - quad[0], quad[3] - quad[0]))
    if abs(area) < 4.0:
        raise CalibrationError("The four corners do not outline the box; click them again.")
    return quad


def focal_from_rectangle(corners_px: np.ndarray, size: tuple[int, int]) -> float | None:
    """Focal length (pixels) from the image of a rectangle of known aspect, or None.

    Args:
        corners_px: (4, 2) ordered rim corners.
        size: (width, height) of the image; the principal point is its centre.
    """
    w, h = size
    centred = np.asarray(corners_px, float) - [(w - 1) / 2, (h - 1) / 2]
    H, _ = cv2.findHomography(RIM_OBJECT[:, :2], centred)
    if H is None:
        return None
    h1, h2 = H[:, 0], H[:, 1]
    candidates = []
    den1 = h1[2] * h2[2]
    if abs(den1) > 1e-12:
        candidates.append(-(h1[0] * h2[0] + h1[1] * h2[1]) / den1)
    den2 = h1[2] ** 2 - h2[2] ** 2
    if abs(den2) > 1e-12:
        candidates.append(-(h1[0] ** 2 + h1[1] ** 2 - h2[0] ** 2 - h2[1] ** 2) / den2)
    good = [math.sqrt(f2) for f2 in candidates if f2 > 0]
    return float(np.median(good)) if good else None


def calibrate_corners(
    corners_px: np.ndarray,
    size: tuple[int, int],
    focal_px: float | None = None,
    params: CornersParams | None = None,
) -> CornersResult:
    """Camera pitch and roll from the box's four top-rim corners.

    Args:
        corners_px: (4, 2) pixel (x, y) of the rim corners, any order.
        size: (width, height) of the frame they were clicked on.
        focal_px: focal length in pixels if known (metadata or a saved camera setup).
        params: focal-length fallbacks.

    Returns:
        CornersResult (degrees; pitch positive = looking down).

    Raises:
        CalibrationError: the corners do not form a plausible box outline.
    """
    params = params or CornersParams()
    quad = order_corners(corners_px)
    if not is_convex(quad):  # no pose to speak of: say so before fitting one
        raise CalibrationError(
            "These clicks do not outline the box's top rim: one click lies inside the other "
            f"three, so they do not make a rectangle. Click the rim's four corners in this "
            f"order: {CLICK_ORDER}."
        )
    w, _ = size
    lo, hi = (focal_from_hfov(w, a) for a in params.hfov_range_deg[::-1])
    source = "given"
    if focal_px is None:
        est = focal_from_rectangle(quad, size)
        if est is not None and lo <= est <= hi:
            focal_px, source = est, "rectangle"
        else:
            focal_px = focal_from_hfov(w, params.hfov_prior_deg)
            source = "prior"
    K = intrinsics(focal_px, size)
    ok, rvec, tvec = cv2.solvePnP(RIM_OBJECT, quad, K, np.zeros(4), flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise CalibrationError("The box corners could not be turned into a camera pose.")
    rot, _ = cv2.Rodrigues(rvec)
    proj, _ = cv2.projectPoints(RIM_OBJECT, rvec, tvec, K, np.zeros(4))
    err = float(np.linalg.norm(proj.reshape(-1, 2) - quad, axis=1).mean())
    up_cam = rot[:, 2]
    if float(tvec.ravel()[2]) <= 0:
        raise CalibrationError(
            f"The box corners put the box behind the camera; click them in this order: "
            f"{CLICK_ORDER}."
        )
    pitch, roll = pitch_roll_from_up(up_cam)
    aspect = rectified_aspect(quad, K)
    log.debug("corners: pitch %.2f roll %.2f f %.0f (%s) err %.2f px aspect %.2f", pitch, roll,
              focal_px, source, err, aspect)  # fmt: skip
    problems = rim_problems(quad, err, aspect, pitch, roll, params)
    if problems:
        raise CalibrationError(
            "These clicks do not outline the box's top rim: " + "; ".join(problems)
            + f". Click the rim's four corners in this order: {CLICK_ORDER}."
        )  # fmt: skip
    return CornersResult(pitch, roll, float(focal_px), source, quad, err, aspect)


def rim_problems(
    quad: np.ndarray, residual_px: float, aspect: float, pitch_deg: float, roll_deg: float,
    params: CornersParams,
) -> list[str]:  # fmt: skip
    """What is wrong with four ordered clicks (4, 2) as the box's top rim; [] when plausible."""
    problems = []
    size = float(np.sqrt(abs(0.5 * np.cross(quad[2] - quad[0], quad[3] - quad[1]))))
    if residual_px > params.max_residual_frac * max(size, 1.0):
        problems.append(
            f"no rectangle of the box's shape fits them (off by {residual_px:.0f} px on average)"
        )
    lo, hi = params.aspect_range
    if not lo <= aspect <= hi:
        problems.append(
            f"seen from above they outline a shape {aspect:.1f} times as long as deep, "
            f"the box's rim is {RIM_ASPECT:.1f}"
        )
    if pitch_deg > 70.0 or abs(roll_deg) > 60.0:  # the "rim" would face the camera or hang
        problems.append(
            "they look like an upright surface facing the camera (a wall?), not the rim lying "
            "flat on the table"
        )
    else:
        problems += plausible(pitch_deg, roll_deg)
    return problems
