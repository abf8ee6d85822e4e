"""The known BBT box as geometry: a CPU box segmenter and a point map from a fitted box model.

The Box and Block Test box (Mathiowetz 1985) is 53.7 × 25.4 × 8.5 cm with a central partition
15.2 cm high. Its size and shape are known, so a box mask constrains the camera: the default
point-map source fits the projected silhouette of the box model (camera pitch, roll, the box's
yaw, distance, image position and the focal length, with a weak field-of-view prior) to the
stabilised mask, then ray-casts the fitted model into a point map. Camera and world frames are
those of ``worker.pipeline.kinematics`` (OpenCV camera axes; world y down along gravity;
world = camera_to_world(pitch, roll) @ camera). The table is the plane y = 0 and the box stands
on it with its front face towards the camera.

The default segmenter is a wood-colour prior (hue/saturation band, largest component, holes
filled): what a clinic's plain wooden box looks like, with no model weights. It labels box
pixels 2 (rest of box); the front face (1) comes from the fitted model.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import cv2
import numpy as np
from scipy.optimize import minimize

from worker.pipeline.calibration.masks import FRONT, REST
from worker.pipeline.calibration.normals import PointMap
from worker.pipeline.errors import CalibrationError
from worker.pipeline.kinematics import camera_to_world

log = logging.getLogger(__name__)

BOX_LENGTH_M = 0.537
BOX_WIDTH_M = 0.254
BOX_HEIGHT_M = 0.085
PARTITION_HEIGHT_M = 0.152
FLOOR_HEIGHT_M = 0.01


# ---------------------------------------------------------------------------------------------
# The box model


DEFAULT_HFOV_DEG = 65.0  # a phone's main camera, when nothing better is known


def focal_from_hfov(width_px: float, hfov_deg: float = DEFAULT_HFOV_DEG) -> float:
    """Focal length (px) of a pinhole camera ``width_px`` wide with this horizontal view angle."""
    return (width_px / 2) / math.tan(math.radians(hfov_deg) / 2)


def intrinsics(focal_px: float, size: tuple[int, int]) -> np.ndarray:
    """(3, 3) pinhole matrix, principal point at the centre of an image of ``size`` (w, h)."""
    w, h = size
    return np.array([[focal_px, 0, (w - 1) / 2], [0, focal_px, (h - 1) / 2], [0, 0, 1.0]])


def box_axes(yaw_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World directions of the box's length (ex), depth away from the camera (ez) and up."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return np.array([c, 0.0, -s]), np.array([s, 0.0, c]), np.array([0.0, -1.0, 0.0])


def box_faces(
    yaw_deg: float, center: np.ndarray
) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """The box's rectangles as (name, origin, edge a, edge b), world metres.

    ``center`` is the bottom centre on the table. Walls have no thickness; "front" is the wall
    nearest the camera (local depth −width/2); the partition runs front to back at mid-length.
    """
    ex, ez, up = box_axes(yaw_deg)
    L, W, H = BOX_LENGTH_M, BOX_WIDTH_M, BOX_HEIGHT_M

    def at(x: float, y: float, z: float) -> np.ndarray:
        return np.asarray(center, float) + x * ex + y * up + z * ez

    return [
        ("front", at(-L / 2, 0, -W / 2), L * ex, H * up),
        ("back", at(-L / 2, 0, W / 2), L * ex, H * up),
        ("left", at(-L / 2, 0, -W / 2), W * ez, H * up),
        ("right", at(L / 2, 0, -W / 2), W * ez, H * up),
        ("floor", at(-L / 2, FLOOR_HEIGHT_M, -W / 2), L * ex, W * ez),
        ("partition", at(0, 0, -W / 2), W * ez, PARTITION_HEIGHT_M * up),
    ]


def _face_local() -> np.ndarray:
    """(6, 4, 3) corners of ``box_faces`` in box coordinates (length, height, depth)."""
    out = []
    for _, o, a, b in box_faces(0.0, np.zeros(3)):
        quad = np.array([o, o + a, o + a + b, o + b])
        out.append(quad * [1.0, -1.0, 1.0])  # world y is down; box height is up
    return np.array(out)


def box_corners(yaw_deg: float, center: np.ndarray) -> np.ndarray:
    """(4, 3) world top-rim corners: front-left, front-right, back-right, back-left."""
    ex, ez, up = box_axes(yaw_deg)
    top = np.asarray(center, float) + BOX_HEIGHT_M * up
    L, W = BOX_LENGTH_M / 2, BOX_WIDTH_M / 2
    return np.array([top - L * ex - W * ez, top + L * ex - W * ez, top + L * ex + W * ez,
                     top - L * ex + W * ez])  # fmt: skip


def ray_hits(
    origin: np.ndarray, dirs: np.ndarray, o: np.ndarray, a: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intersect rays with the rectangle o + s·a + t·b, s, t in [0, 1].

    Args:
        origin: (3,) ray origin; dirs: (..., 3) directions.

    Returns:
        (distance along dirs, inf where missed; s; t), each of shape dirs.shape[:-1].
    """
    n = np.cross(a, b)
    denom = dirs @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((o - origin) @ n) / denom
        p = origin + t[..., None] * dirs
        pa = (p - o) @ a / (a @ a)
        pb = (p - o) @ b / (b @ b)
    ok = (t > 0) & (pa >= 0) & (pa <= 1) & (pb >= 0) & (pb <= 1) & np.isfinite(t)
    return np.where(ok, t, np.inf), pa, pb


@dataclass(frozen=True)
class BoxPose:
    """Camera and box: the unknowns the fit solves for.

    Attributes:
        pitch_deg, roll_deg: camera orientation (kinematics convention).
        yaw_deg: the box's turn about the vertical.
        distance_m: camera to the box's volume centre.
        u, v: image position (pixels) of the box's volume centre.
        focal_px: focal length; principal point at the image centre.
        size: (width, height) pixels.
    """

    pitch_deg: float
    roll_deg: float
    yaw_deg: float
    distance_m: float
    u: float
    v: float
    focal_px: float
    size: tuple[int, int]

    @cached_property
    def K(self) -> np.ndarray:  # noqa: N802 - the usual name of the intrinsic matrix
        return intrinsics(self.focal_px, self.size)

    @cached_property
    def rotation(self) -> np.ndarray:
        return camera_to_world(self.pitch_deg, self.roll_deg)

    def box_center(self) -> np.ndarray:
        """(3,) world position of the box's bottom centre, camera at the origin."""
        ray = np.linalg.solve(self.K, np.array([self.u, self.v, 1.0]))
        mid = self.distance_m * (self.rotation @ (ray / np.linalg.norm(ray)))
        return mid + np.array([0.0, BOX_HEIGHT_M / 2, 0.0])

    def project(self, world: np.ndarray) -> np.ndarray:
        """(N, 3) world metres -> (N, 2) pixels (camera at the world origin)."""
        cam = np.asarray(world, float) @ self.rotation
        uvw = cam @ self.K.T
        return uvw[:, :2] / np.maximum(uvw[:, 2:3], 1e-6)

    def face_polygons(self) -> np.ndarray:
        """Each face's projected quadrilateral, (6, 4, 2) pixels, in ``box_faces`` order."""
        ex, ez, up = box_axes(self.yaw_deg)
        world = self.box_center() + _FACE_LOCAL @ np.stack([ex, up, ez])  # (6, 4, 3)
        return self.project(world.reshape(-1, 3)).reshape(6, 4, 2)

    def corners_px(self) -> np.ndarray:
        """(4, 2) top-rim corners in the image (front-left, front-right, back-right, back-left)."""
        return self.project(box_corners(self.yaw_deg, self.box_center()))


def render_silhouette(
    pose: BoxPose, supersample: int = 4, roi: tuple[int, int, int, int] | None = None
) -> np.ndarray:
    """The box model's silhouette as pixel coverage, float32 in [0, 1].

    Polygons are filled on a ``supersample``-times finer grid and area-averaged down, so each
    pixel holds the fraction of it the box covers (``cv2.fillPoly`` alone fattens the shape by
    half a pixel).

    Args:
        pose: camera and box.
        supersample: anti-aliasing factor.
        roi: (x0, y0, x1, y1) window to render (default: the whole image).

    Returns:
        (y1 − y0, x1 − x0) coverage.
    """
    x0, y0, x1, y1 = roi or (0, 0, *pose.size)
    w, h = x1 - x0, y1 - y0
    ss = supersample
    fine = np.zeros((h * ss, w * ss), np.uint8)
    quads = np.round(((pose.face_polygons() - [x0, y0] + 0.5) * ss - 0.5) * 16).astype(np.int32)
    for pts in quads:
        cv2.fillPoly(fine, [pts], (255,), lineType=cv2.LINE_8, shift=4)
    out = cv2.resize(fine, (w, h), interpolation=cv2.INTER_AREA) if ss > 1 else fine
    return out.astype(np.float32) / 255.0


def raycast(pose: BoxPose, roi: tuple[int, int, int, int] | None = None) -> tuple[np.ndarray, ...]:
    """Ray-cast the box model.

    Args:
        pose: camera and box.
        roi: (x0, y0, x1, y1) pixel window to cast (default: the whole image).

    Returns:
        (points (H, W, 3) camera frame metres, NaN off the box; mask (H, W) uint8 3-class).
    """
    w, h = pose.size
    x0, y0, x1, y1 = roi or (0, 0, w, h)
    u, v = np.meshgrid(np.arange(x0, x1, dtype=float), np.arange(y0, y1, dtype=float))
    cam_dirs = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(pose.K).T
    dirs = cam_dirs @ pose.rotation.T
    best = np.full(u.shape, np.inf)
    label = np.zeros(u.shape, np.uint8)
    origin = np.zeros(3)
    for name, o, a, b in box_faces(pose.yaw_deg, pose.box_center()):
        t, _, _ = ray_hits(origin, dirs, o, a, b)
        closer = t < best
        best = np.where(closer, t, best)
        outer = (dirs @ np.cross(a, b)) < 0 if name == "front" else np.zeros(u.shape, bool)
        label = np.where(closer, np.where(outer, FRONT, REST), label)
    points = np.full((h, w, 3), np.nan)
    mask = np.zeros((h, w), np.uint8)
    hit = np.isfinite(best)
    pts = np.where(hit[..., None], cam_dirs * best[..., None], np.nan)
    points[y0:y1, x0:x1] = pts
    mask[y0:y1, x0:x1] = label
    return points, mask


_FACE_LOCAL = _face_local()


# ---------------------------------------------------------------------------------------------
# Default segmenter: a wood-colour prior


@dataclass(frozen=True)
class WoodColorParams:
    """Colour band of a plain wooden BBT box (OpenCV HSV: hue 0-180, sat/value 0-255).

    Attributes:
        hue: the hue range wood can take under any white balance; the band actually used is
            ``hue_half_width`` either side of the most common hue inside it (adapts to the
            camera's colour cast).
        hue_half_width: half width of that band.
        sat: saturation range; min_value: darkest accepted pixel.
        work_px: frames are segmented at this long side, then scaled back.
        open_px, close_px: morphological opening / closing kernel at work size.
    """

    hue: tuple[int, int] = (6, 30)
    hue_half_width: int = 6
    sat: tuple[int, int] = (50, 225)
    min_value: int = 40
    work_px: int = 320
    open_px: int = 3
    close_px: int = 5


class WoodColorSegmenter:
    """Box pixels by colour: the most saturated wood-coloured component, holes filled.

    Labels box pixels REST (2); it cannot tell the front face apart, the point-map source does.
    """

    name = "wood_color"

    def __init__(self, params: WoodColorParams | None = None) -> None:
        self.params = params or WoodColorParams()

    def segment(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB -> (H, W) uint8 in {0, 2}."""
        return segment_wood(rgb, self.params)


def segment_wood(rgb: np.ndarray, params: WoodColorParams) -> np.ndarray:
    """Wood-colour box mask (see WoodColorSegmenter), (H, W, 3) uint8 -> (H, W) uint8 {0, 2}."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb must be (H, W, 3), got {rgb.shape}")
    h, w = rgb.shape[:2]
    scale = min(1.0, params.work_px / max(h, w))
    small = cv2.resize(rgb, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)
    hsv = cv2.cvtColor(small, cv2.COLOR_RGB2HSV)
    lo = np.array([params.hue[0], params.sat[0], params.min_value], np.uint8)
    hi = np.array([params.hue[1], params.sat[1], 255], np.uint8)
    candidates = cv2.inRange(hsv, lo, hi)
    sel = candidates > 0
    sat_excess = hsv[..., 1][sel].astype(float) - params.sat[0]
    hist = np.bincount(hsv[..., 0][sel], weights=sat_excess, minlength=181)[: params.hue[1] + 1]
    if hist.sum() > 0:
        peak = int(np.argmax(np.convolve(hist, np.ones(5), mode="same")))
        lo[0] = max(params.hue[0], peak - params.hue_half_width)
        hi[0] = min(params.hue[1], peak + params.hue_half_width)
    m = cv2.inRange(hsv, lo, hi)
    m = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((params.open_px,) * 2, np.uint8))
    m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, np.ones((params.close_px,) * 2, np.uint8))
    n, lab = cv2.connectedComponents(m, connectivity=8)
    if n <= 1:
        return np.zeros((h, w), np.uint8)
    # The box is the component with the most saturation above the floor (a pale wall or table
    # may pass the band in places, but weakly).
    excess = np.clip(hsv[..., 1].astype(float) - params.sat[0], 0, None)
    weight = np.bincount(lab.ravel(), weights=excess.ravel(), minlength=n)[1:]
    best = 1 + int(np.argmax(weight))
    m = np.where(lab == best, 255, 0).astype(np.uint8)
    m = fill_holes(m)
    big = cv2.resize(m, (w, h), interpolation=cv2.INTER_LINEAR) >= 128
    return np.where(big, REST, 0).astype(np.uint8)


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """Fill the background holes of a uint8 0/255 mask (what is not reachable from outside)."""
    padded = np.pad(mask, 1)
    flood = padded.copy()
    ff = np.zeros((padded.shape[0] + 2, padded.shape[1] + 2), np.uint8)
    cv2.floodFill(flood, ff, (0, 0), (255,))
    holes = cv2.bitwise_not(flood)[1:-1, 1:-1]
    return mask | holes


# ---------------------------------------------------------------------------------------------
# Default point-map source: fit the box model's silhouette


@dataclass(frozen=True)
class BoxFitParams:
    """Silhouette fit of the box model.

    Attributes:
        work_px: the mask is fitted at this long side.
        hfov_prior_deg: horizontal field of view assumed when nothing else is known (phones:
            about 65-70° in video mode).
        focal_prior_weight: weight of the log-focal prior (0 = focal fully free).
        focal_px: a known focal length (pixels, full size) fixes it.
        start_pitches_deg, start_yaws_deg: starting points of the scouting searches.
        scout_iter: Nelder-Mead iterations of each scouting search.
        refine_best: how many of the best scouts are refined.
        max_iter: Nelder-Mead iterations per start.
        restarts: at most this many restarts of the search from its best point.
        supersample: silhouette anti-aliasing factor.
    """

    work_px: int = 200
    hfov_prior_deg: float = 65.0
    focal_prior_weight: float = 0.02
    focal_px: float | None = None
    start_pitches_deg: tuple[float, ...] = (10.0, 32.0)
    start_yaws_deg: tuple[float, ...] = (-10.0, 0.0, 10.0)
    scout_iter: int = 150
    refine_best: int = 1
    max_iter: int = 700
    restarts: int = 4
    supersample: int = 3


@dataclass(frozen=True)
class BoxFit:
    """A fitted box: the pose, how well its silhouette matches (soft IoU) and the residual."""

    pose: BoxPose
    iou: float


def _soft_iou(a: np.ndarray, b: np.ndarray, weight: np.ndarray | None = None) -> float:
    inter, union = np.minimum(a, b), np.maximum(a, b)
    if weight is not None:
        inter, union = inter * weight, union * weight
    total = float(union.sum())
    return float(inter.sum()) / total if total > 0 else 0.0


def _nelder_mead(
    cost: Any, x: np.ndarray, step: np.ndarray, maxiter: int, xatol: float, fatol: float
) -> Any:
    simplex = np.vstack([x, x + np.diag(step)])
    return minimize(cost, x, method="Nelder-Mead",
                    options={"maxiter": maxiter, "xatol": xatol, "fatol": fatol,
                             "initial_simplex": simplex})  # fmt: skip


def fit_box(
    box_mask: np.ndarray, params: BoxFitParams | None = None, weight: np.ndarray | None = None
) -> BoxFit:
    """Fit the box model's silhouette to a binary box mask.

    Args:
        box_mask: (H, W) bool, the stabilised box mask (front + rest).
        params: fit settings.
        weight: (H, W) trust in each mask pixel, [0, 1] (e.g. how much the frames agreed
            there: a hand that often hid a corner leaves it uncertain); None = all 1.

    Returns:
        BoxFit with the pose at full image size.

    Raises:
        CalibrationError: the mask is empty.
    """
    params = params or BoxFitParams()
    box_mask = np.asarray(box_mask, bool)
    h, w = box_mask.shape
    ys, xs = np.nonzero(box_mask)
    if xs.size < 50:
        raise CalibrationError("No box was found to calibrate from.")
    s = min(1.0, params.work_px / max(h, w))
    ws, hs = round(w * s), round(h * s)
    target = cv2.resize(box_mask.astype(np.float32), (ws, hs), interpolation=cv2.INTER_AREA)
    # Only a window around the box matters: crop to it (with a margin) to save time.
    tys, txs = np.nonzero(target > 0)
    mx, my = int(0.25 * (np.ptp(txs) + 1)) + 2, int(0.5 * (np.ptp(tys) + 1)) + 2
    roi = (max(int(txs.min()) - mx, 0), max(int(tys.min()) - my, 0),
           min(int(txs.max()) + mx + 1, ws), min(int(tys.max()) + my + 1, hs))  # fmt: skip
    target = target[roi[1] : roi[3], roi[0] : roi[2]]
    wmap = None
    if weight is not None:
        wmap = cv2.resize(np.asarray(weight, np.float32), (ws, hs), interpolation=cv2.INTER_AREA)
        wmap = wmap[roi[1] : roi[3], roi[0] : roi[2]]
    f0 = params.focal_px or focal_from_hfov(w, params.hfov_prior_deg)
    small_size = (ws, hs)
    sx, sy = ws / w, hs / h

    def pose_of(x: np.ndarray) -> BoxPose:
        f = f0 * math.exp(x[6]) if params.focal_px is None else f0
        return BoxPose(float(x[0]), float(x[1]), float(x[2]), float(math.exp(x[3])),
                       float(x[4]) * w, float(x[5]) * h, f, (w, h))  # fmt: skip

    def cost(x: np.ndarray) -> float:
        if not (-5 < x[0] < 85 and -30 < x[1] < 30 and -45 < x[2] < 45 and abs(x[6]) < 0.8):
            return 2.0
        pose = pose_of(x)
        small = BoxPose(pose.pitch_deg, pose.roll_deg, pose.yaw_deg, pose.distance_m,
                        (pose.u + 0.5) * sx - 0.5, (pose.v + 0.5) * sy - 0.5, pose.focal_px * sx,
                        small_size)  # fmt: skip
        sil = render_silhouette(small, params.supersample, roi)
        fit = _soft_iou(sil, target, wmap)
        return 1.0 - fit + params.focal_prior_weight * float(x[6]) ** 2

    # Start: centre of the mask's bounding box; distance from its width at the prior focal.
    x0, x1, y0, y1 = xs.min(), xs.max(), ys.min(), ys.max()
    width_px = max(x1 - x0, 4)
    dist0 = BOX_LENGTH_M * f0 / width_px
    centre = ((x0 + x1) / 2 / w, (y0 + 0.6 * (y1 - y0)) / h)
    wide = np.array([8.0, 4.0, 8.0, 0.15, 0.03, 0.03, 0.2])
    # Scout from a few pitch × yaw starts (roll and yaw trade off, and Nelder-Mead settles in
    # the nearest dip), then refine the most promising ones.
    scouts = []
    for p0 in params.start_pitches_deg:
        for y0_ in params.start_yaws_deg:
            start = np.array([p0, 0.0, y0_, math.log(dist0), *centre, 0.0])
            scouts.append(_nelder_mead(cost, start, wide, params.scout_iter, 1e-3, 1e-5))
    scouts.sort(key=lambda r: float(r.fun))
    best: Any = None
    for res in scouts[: params.refine_best]:
        res = _nelder_mead(cost, res.x, wide * 0.5, params.max_iter, 1e-3, 1e-5)
        # Nelder-Mead stalls on this piecewise-smooth cost: restart it from its best point with
        # a fresh, smaller simplex until a restart no longer helps.
        step = np.array([3.0, 1.5, 3.0, 0.05, 0.01, 0.01, 0.08])
        for _ in range(params.restarts):
            again = _nelder_mead(cost, res.x, step, params.max_iter, 1e-4, 1e-6)
            improved = float(res.fun - again.fun)
            if again.fun < res.fun:
                res = again
            if improved < 1e-4:
                break
            step = step * 0.5
        if best is None or res.fun < best.fun:
            best = res
    pose = pose_of(best.x)
    fit_iou = 1.0 - float(best.fun) + params.focal_prior_weight * float(best.x[6]) ** 2
    log.debug("box fit: pitch %.2f roll %.2f yaw %.2f f %.0f iou %.3f", pose.pitch_deg,
              pose.roll_deg, pose.yaw_deg, pose.focal_px, fit_iou)  # fmt: skip
    return BoxFit(pose, fit_iou)


def fit_confidence(fit_iou: float) -> float:
    """Map a silhouette soft IoU to a confidence in [0, 1] (0.85 -> 0, 0.97 -> 1)."""
    return float(np.clip((fit_iou - 0.85) / 0.12, 0.0, 1.0))


class BoxGeometryPointMap:
    """Point map of the fitted known-size box model (no learned depth)."""

    name = "box_geometry"

    def __init__(self, params: BoxFitParams | None = None) -> None:
        self.params = params or BoxFitParams()

    def point_map(
        self, rgb: np.ndarray, mask: np.ndarray, weight: np.ndarray | None = None
    ) -> PointMap:
        """(H, W, 3) RGB, (H, W) 3-class mask -> PointMap of the fitted box.

        The front-face mask is the mask's own class 1 where it has one, else the fitted
        model's front face within the box mask. ``weight`` (H, W) in [0, 1] down-weights
        uncertain mask pixels in the fit.
        """
        mask = np.asarray(mask)
        fit = fit_box(mask > 0, self.params, weight)
        h, w = mask.shape
        ys, xs = np.nonzero(mask > 0)
        pad = 4
        roi = (max(int(xs.min()) - pad, 0), max(int(ys.min()) - pad, 0),
               min(int(xs.max()) + pad + 1, w), min(int(ys.max()) + pad + 1, h))  # fmt: skip
        points, model_mask = raycast(fit.pose, roi)
        front = mask == FRONT
        if not front.any():
            front = (model_mask == FRONT) & (mask > 0)
        return PointMap(
            points=points,
            front=front,
            confidence=fit_confidence(fit.iou),
            details={
                "fit_iou": round(fit.iou, 4),
                "focal_px": round(fit.pose.focal_px, 1),
                "fit_pitch_deg": round(fit.pose.pitch_deg, 3),
                "roll_deg": round(fit.pose.roll_deg, 3),
                "yaw_deg": round(fit.pose.yaw_deg, 3),
                "box_corners_px": np.round(fit.pose.corners_px(), 1).tolist(),
            },
            model_mask=model_mask,
        )
