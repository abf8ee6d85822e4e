"""Edge refinement of the box fit: the model's visible edges aligned with the image's edges.

A silhouette pins the camera's pitch down only weakly (a steeper pitch, a longer focal length
and another distance draw nearly the same outline). The box's inner edges do not trade off that
way: where the floor meets the back and side walls, the partition's top and foot, the front
rim and the front bottom edge. ``refine_with_edges`` starts from the silhouette fit
(``boxfit.fit_box``) and moves the same seven unknowns so that the model's visible edges,
projected, fall on edges of the image (oriented chamfer distance to Canny edges of the frames'
median, which the moving arm mostly leaves), keeping the silhouette in the cost. How many of
the model's visible edge points then lie on an image edge (``EdgeFit.support``) is evidence of
its own: a wrong pose draws its inner edges where the image has none.

Geometry as in ``box``: box coordinates (length x, height y up, depth z away from the camera),
zero-thickness walls, the floor ``FLOOR_HEIGHT_M`` up, the partition at mid-length.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from worker.pipeline.calibration import kernels
from worker.pipeline.calibration.box import (
    BOX_HEIGHT_M,
    BOX_LENGTH_M,
    BOX_WIDTH_M,
    FLOOR_HEIGHT_M,
    PARTITION_HEIGHT_M,
    BoxPose,
    box_axes,
)
from worker.pipeline.calibration.boxfit import (
    BoxFitParams,
    SilhouetteCost,
    _nelder_mead,
    silhouette_cost,
)

_L, _W, _H = BOX_LENGTH_M / 2, BOX_WIDTH_M / 2, BOX_HEIGHT_M
_F, _P = FLOOR_HEIGHT_M, PARTITION_HEIGHT_M
_E = 0.002  # metres: a point just off its faces, on the side it is seen from

# (name, start, end, offset) in box coordinates; the offset moves the visibility probe off the
# faces the edge lies on (towards where it is seen from), so those faces do not hide it. An x
# offset of NaN means "towards the camera's side of the partition".
_EDGE_TABLE = (
    # outer: rim, front bottom, the vertical corners, the side walls' feet
    ("front rim", (-_L, _H, -_W), (_L, _H, -_W), (0, _E, -_E)),
    ("back rim", (-_L, _H, _W), (_L, _H, _W), (0, _E, 0)),
    ("left rim", (-_L, _H, -_W), (-_L, _H, _W), (0, _E, 0)),
    ("right rim", (_L, _H, -_W), (_L, _H, _W), (0, _E, 0)),
    ("front bottom", (-_L, 0, -_W), (_L, 0, -_W), (0, _E, -_E)),
    ("left bottom (outside)", (-_L, 0, -_W), (-_L, 0, _W), (-_E, _E, 0)),
    ("right bottom (outside)", (_L, 0, -_W), (_L, 0, _W), (_E, _E, 0)),
    ("front-left corner", (-_L, 0, -_W), (-_L, _H, -_W), (-_E, 0, -_E)),
    ("front-right corner", (_L, 0, -_W), (_L, _H, -_W), (_E, 0, -_E)),
    ("back-left corner (outside)", (-_L, 0, _W), (-_L, _H, _W), (-_E, 0, _E)),
    ("back-right corner (outside)", (_L, 0, _W), (_L, _H, _W), (_E, 0, _E)),
    # inside: the floor's edges, the back corners, the partition
    ("floor - back wall", (-_L, _F, _W), (_L, _F, _W), (0, _E, -_E)),
    ("floor - left wall", (-_L, _F, -_W), (-_L, _F, _W), (_E, _E, 0)),
    ("floor - right wall", (_L, _F, -_W), (_L, _F, _W), (-_E, _E, 0)),
    ("floor - front wall", (-_L, _F, -_W), (_L, _F, -_W), (0, _E, _E)),
    ("back-left corner (inside)", (-_L, _F, _W), (-_L, _H, _W), (_E, 0, -_E)),
    ("back-right corner (inside)", (_L, _F, _W), (_L, _H, _W), (-_E, 0, -_E)),
    ("partition top", (0, _P, -_W), (0, _P, _W), (0, _E, 0)),
    ("partition front, above the rim", (0, _H, -_W), (0, _P, -_W), (np.nan, 0, -_E)),
    ("partition back", (0, _F, _W), (0, _P, _W), (np.nan, 0, -_E)),
    ("partition foot", (0, _F, -_W), (0, _F, _W), (np.nan, _E, 0)),
)  # fmt: skip
EDGE_NAMES = tuple(name for name, *_ in _EDGE_TABLE)
_EDGES = np.array([ends for _, *ends in _EDGE_TABLE], float)
FIRST_INNER = EDGE_NAMES.index("floor - back wall")  # from here on, edges inside the box


@dataclass(frozen=True)
class EdgeFitParams:
    """Edge refinement settings.

    Attributes:
        work_px: edges are found and matched at this long side (pixels).
        spacing_m: edge sample spacing along the model's edges (metres).
        truncate_px: chamfer distances are capped here (at ``work_px``): an edge point farther
            from any image edge than this counts as unsupported, whatever the distance.
        support_px: an edge point this close to an image edge of its orientation is supported.
        bins: edge orientation bins over 180°.
        edge_quantile: Canny's high threshold is this quantile of the gradient magnitude
            around the box (so a box in shade has edges too); the low one is ``canny_ratio``
            of it, and neither goes below ``min_gradient`` (Sobel units).
        silhouette_weight: weight of the silhouette cost (1 − soft IoU) beside the mean
            chamfer (in units of ``truncate_px``).
        max_iter: Nelder-Mead iterations of each search.
        coarse_px: the search first runs with these (wider) truncations: a wider basin for a
            silhouette fit many degrees off.
        coarse_iter: Nelder-Mead iterations of each coarse search.
        max_pitch_change_deg, max_pitch_deg: the refined pitch stays this close to the
            silhouette fit's and below this (near 80° the box's inside, seen from above, has
            edges that fit a wrong pose, and its front face vanishes).
        restarts: at most this many restarts of the fine search from its best point.
        restart_iter, restart_tol: each restart's Nelder-Mead iterations and (x, cost)
            tolerances. The restart used to polish to (1e-4, 1e-6) for up to 400 iterations,
            40 % of the refinement's evaluations; on the tuning scenes (seeds 0-119) either
            limit alone moved no pitch by more than 0.25° (median 0.001°).
        start_max_iter, start_restarts: the silhouette fit that starts the refinement runs
            with these (``BoxFitParams.max_iter``, ``restarts``): the edges do the fine work,
            so a rough start is enough and much cheaper. Measured on seeds 100000-100039:
            one scene fewer trusted at 0.5 (22/40), as many with the spread rule (24/40),
            p95 error 2.60 -> 2.00°; a coarser start (``work_px`` 150, or 100 scout iterations) and
            fewer edge iterations (300, coarse 120) lost coverage or accuracy.

    Tried on the tuning scenes and not kept: starts at ±8° of pitch (fixed three scenes,
    broke three, twice the time) and fitting the lens's radial distortion as an eighth unknown
    (no gain).
    """

    work_px: int = 640
    spacing_m: float = 0.008
    truncate_px: float = 5.0
    support_px: float = 1.5
    bins: int = 8
    edge_quantile: float = 0.85
    canny_ratio: float = 0.4
    min_gradient: float = 8.0
    silhouette_weight: float = 2.0
    max_iter: int = 400
    coarse_px: tuple[float, ...] = (15.0,)
    coarse_iter: int = 200
    max_pitch_change_deg: float = 12.0
    max_pitch_deg: float = 70.0
    restarts: int = 1
    restart_iter: int = 200
    restart_tol: tuple[float, float] = (1e-3, 1e-5)
    start_max_iter: int = 300
    start_restarts: int = 0


@dataclass(frozen=True)
class EdgeMap:
    """Oriented distance maps of an image's edges.

    Attributes:
        dist: (bins, h, w) float32 distance (work pixels) to the nearest edge pixel whose
            orientation falls in each bin (or a neighbouring one).
        scale: work pixels per full-size pixel.
    """

    dist: np.ndarray
    scale: float


@dataclass(frozen=True)
class EdgeFit:
    """A pose refined on edges.

    Attributes:
        pose: the refined pose (full image size).
        iou: its silhouette's soft IoU with the mask (as ``boxfit.BoxFit.iou``).
        chamfer_px: mean truncated distance of its visible edge points to the image's edges.
        support: fraction of its visible edge points within ``support_px`` of an image edge.
        inner_support: the same over the inside edges only (floor, back corners, partition).
    """

    pose: BoxPose
    iou: float
    chamfer_px: float
    support: float
    inner_support: float


def edge_map(still: np.ndarray, box: np.ndarray, params: EdgeFitParams) -> EdgeMap:
    """Canny edges of an image at ``work_px``, split by orientation into distance maps.

    Args:
        still: (h, w, 3) uint8 RGB, the scene at any size of the frames' aspect (e.g.
            ``frames.still_image``).
        box: (H, W) bool, the box mask at the frames' full size (the poses' size): the
            thresholds adapt to the gradients around it.
        params: settings.
    """
    h, w = still.shape[:2]
    size = (w, h)
    if max(h, w) > params.work_px:
        k = params.work_px / max(h, w)
        size = (round(w * k), round(h * k))
    s = size[0] / box.shape[1]
    small = cv2.resize(still, size, interpolation=cv2.INTER_AREA) if size != (w, h) else still
    grey = cv2.GaussianBlur(cv2.cvtColor(small, cv2.COLOR_RGB2GRAY), (5, 5), 1.0)
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
    near = cv2.dilate(cv2.resize(np.asarray(box, np.uint8), size, interpolation=cv2.INTER_NEAREST),
                      np.ones((9, 9), np.uint8)) > 0  # fmt: skip
    mag = np.hypot(gx, gy)[near] if near.any() else np.hypot(gx, gy).ravel()
    high = max(float(np.quantile(mag, params.edge_quantile)), params.min_gradient)
    low = max(params.canny_ratio * high, params.min_gradient * params.canny_ratio)
    edges = cv2.Canny(grey, low, high, L2gradient=True) > 0
    # edge direction = gradient direction + 90°, in [0, π)
    theta = (np.arctan2(gy, gx) + math.pi / 2) % math.pi
    b = params.bins
    pos = theta / math.pi * b
    first = np.floor(pos).astype(int) % b
    other = np.where(pos - np.floor(pos) < 0.5, first - 1, first + 1) % b
    dist = np.empty((b, *edges.shape), np.float32)
    for k in range(b):
        sel = edges & ((first == k) | (other == k))
        dist[k] = cv2.distanceTransform((~sel).astype(np.uint8), cv2.DIST_L2, 3)
    return EdgeMap(dist, s)


# The faces as axis-aligned rectangles in box coordinates: (normal axis, its value, then the
# two other axes with their bounds), for the occlusion test.
_FACES = (
    (2, -_W, 0, -_L, _L, 1, 0.0, _H),  # front
    (2, _W, 0, -_L, _L, 1, 0.0, _H),  # back
    (0, -_L, 2, -_W, _W, 1, 0.0, _H),  # left
    (0, _L, 2, -_W, _W, 1, 0.0, _H),  # right
    (1, _F, 0, -_L, _L, 2, -_W, _W),  # floor
    (0, 0.0, 2, -_W, _W, 1, 0.0, _P),  # partition
)


@functools.cache
def _samples(spacing_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The edges sampled every ``spacing_m``: (points (N, 3), probe offsets (N, 3), NaN x =
    the camera's side; unit edge directions (N, 3); edge index (N,) into ``EDGE_NAMES``), box
    coordinates."""
    pts, offs, dirs, edge = [], [], [], []
    for k, (a, b, off) in enumerate(_EDGES):
        n = max(2, round(float(np.linalg.norm(b - a)) / spacing_m))
        t = (np.arange(n) + 0.5) / n
        pts.append(a + t[:, None] * (b - a))
        offs.append(np.broadcast_to(off, (n, 3)))
        dirs.append(np.broadcast_to((b - a) / np.linalg.norm(b - a), (n, 3)))
        edge.append(np.full(n, k))
    return np.concatenate(pts), np.concatenate(offs), np.concatenate(dirs), np.concatenate(edge)


@functools.cache
def _probes(spacing_m: float, camera_right: bool) -> np.ndarray:
    """(N, 3) visibility probes of ``_samples(spacing_m)`` (points + offsets), the NaN x
    offsets resolved to the camera's side of the partition (right: x > 0 in box coords)."""
    local, offs, _, _ = _samples(spacing_m)
    return local + np.where(np.isnan(offs), _E if camera_right else -_E, offs)


@functools.cache
def _edge_dirs() -> np.ndarray:
    """(len(EDGE_NAMES), 3) unit direction of each edge, box coordinates."""
    return np.array([(b - a) / np.linalg.norm(b - a) for a, b, _ in _EDGES])


@dataclass(frozen=True)
class EdgeSamples:
    """The model's edges sampled along their length, as one camera sees them.

    Attributes:
        px: (N, 2) image positions (pixels of the pose's size).
        theta: (N,) each sample's edge direction in the image, radians in [0, π).
        visible: (N,) bool, not hidden by a face of the box (and in front of the camera).
        edge: (N,) int, index into ``EDGE_NAMES``.
    """

    px: np.ndarray
    theta: np.ndarray
    visible: np.ndarray
    edge: np.ndarray

    @property
    def inner(self) -> np.ndarray:
        """(N,) bool: on an edge inside the box (floor, back corners, partition)."""
        return self.edge >= FIRST_INNER


# ``_FACES`` as columns, for the occlusion test of all faces at once
_FACE_COLS = tuple(np.array(col) for col in zip(*_FACES, strict=True))


def _hidden(cam: np.ndarray, probe: np.ndarray) -> np.ndarray:
    """(N,) bool: a face lies between the camera (3,) and each probe point (N, 3), box coords."""
    ax, val, a1, lo1, hi1, a2, lo2, hi2 = _FACE_COLS
    d = probe - cam
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (val - cam[ax]) / d[:, ax]  # (N, faces): where each ray meets each face's plane
        p1 = cam[a1] + t * d[:, a1]
        p2 = cam[a2] + t * d[:, a2]
        on = (t > 0) & (t < 1) & (p1 >= lo1) & (p1 <= hi1) & (p2 >= lo2) & (p2 <= hi2)
    return on.any(axis=1)


def _to_pixels(cam: np.ndarray, pose: BoxPose) -> np.ndarray:
    """(N, 3) camera-frame points -> (N, 2) pixels (``pose.K`` applied by hand)."""
    w, h = pose.size
    z = cam[:, 2:3]
    uv = cam[:, :2] * pose.focal_px + z * np.array([(w - 1) / 2, (h - 1) / 2])
    return uv / np.maximum(z, 1e-6)


def _project_edges(
    pose: BoxPose, spacing_m: float, only_visible: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(px (N, 2), theta (N,), visible (N,) bool, edge (N,)) of the sampled edges; with
    ``only_visible`` just the visible samples are projected (and returned, all True)."""
    local, _, _, edge = _samples(spacing_m)
    ex, ez, up = box_axes(pose.yaw_deg)
    centre = pose.box_center()
    axes = np.stack([ex, up, ez])  # box coords (x, y up, z) -> world (rows)
    cam_box = (-centre) @ axes.T  # the camera in box coordinates
    probes = _probes(spacing_m, math.copysign(1.0, cam_box[0]) > 0)
    visible = ~_hidden(cam_box, probes)
    to_cam = axes @ pose.rotation  # box coords -> camera frame
    if only_visible:
        local, edge = local[visible], edge[visible]
    cam = centre @ pose.rotation + local @ to_cam
    visible = (visible[visible] if only_visible else visible) & (cam[:, 2] > 1e-3)
    ahead = cam + 1e-3 * (_edge_dirs() @ to_cam)[edge]
    px = _to_pixels(cam, pose)
    d = _to_pixels(ahead, pose) - px
    theta = np.arctan2(d[:, 1], d[:, 0]) % math.pi
    return px, theta, visible, edge


def edge_points(pose: BoxPose, spacing_m: float = 0.008) -> EdgeSamples:
    """The model's edges, sampled every ``spacing_m`` metres, and which samples the camera sees.

    Args:
        pose: camera and box.
        spacing_m: sample spacing (metres).

    Example:
        >>> s = edge_points(BoxPose(30.0, 0.0, 0.0, 0.8, 320, 200, 500.0, (640, 360)))
        >>> bool(s.visible[s.edge == EDGE_NAMES.index("floor - front wall")].any())
        False
    """
    return EdgeSamples(*_project_edges(pose, spacing_m, only_visible=False))


def chamfer_numpy(
    pose: BoxPose, emap: EdgeMap, params: EdgeFitParams, truncate_px: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``chamfer`` in numpy: the definition the compiled one (``kernels``) is tested
    against, and what runs where numba is missing."""
    # only the visible samples are projected: the fits call this thousands of times
    px, theta, seen, edge = _project_edges(pose, params.spacing_m, only_visible=True)
    px, theta, inner = px[seen] * emap.scale, theta[seen], edge[seen] >= FIRST_INNER
    b, h, w = emap.dist.shape
    # bilinear lookup (a smooth cost for the simplex search), on the flat maps: one gather
    # per corner instead of three-axis fancy indexing
    x = np.clip(px[:, 0], 0, w - 1.001)
    y = np.clip(px[:, 1], 0, h - 1.001)
    x0, y0 = x.astype(int), y.astype(int)
    fx, fy = x - x0, y - y0
    k = np.floor(theta / math.pi * b).astype(int) % b
    flat = emap.dist.reshape(-1)
    i = (k * h + y0) * w + x0
    d = ((flat[i] * (1 - fx) + flat[i + 1] * fx) * (1 - fy)
         + (flat[i + w] * (1 - fx) + flat[i + w + 1] * fx) * fy)  # fmt: skip
    tau = truncate_px or params.truncate_px
    d = np.minimum(d, tau)
    out = ~((px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h))
    d[out] = tau
    return d, inner


_FACE_TABLE = np.array(_FACES, float)  # (6, 8), for the compiled occlusion test


def chamfer(
    pose: BoxPose, emap: EdgeMap, params: EdgeFitParams, truncate_px: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Truncated distance (work px) of each visible model edge point to the image's edges of its
    orientation, and whether each is inner: ((M,), (M,) bool) over the visible points.

    The fits call this thousands of times: it runs compiled (``kernels``, a fifth of the
    numpy version's time or less), with ``chamfer_numpy``'s arithmetic (equal to rounding).
    """
    jit = kernels.compiled()
    if jit is None:
        return chamfer_numpy(pose, emap, params, truncate_px)
    local, _, _, edge = _samples(params.spacing_m)
    d, inner = np.empty(len(local)), np.empty(len(local), bool)
    m = jit.chamfer_samples(kernels.pose_values(pose), pose.size, BOX_HEIGHT_M, local,
                            _probes(params.spacing_m, True), _probes(params.spacing_m, False),
                            edge, _edge_dirs(), _FACE_TABLE, emap.dist, float(emap.scale),
                            float(truncate_px or params.truncate_px), FIRST_INNER, d,
                            inner)  # fmt: skip
    return d[:m], inner[:m]


def edge_evidence(pose: BoxPose, emap: EdgeMap, params: EdgeFitParams) -> tuple[float, float,
                                                                              float]:  # fmt: skip
    """(mean chamfer px, support, inner support) of a pose's visible edges on an edge map."""
    d, inner = chamfer(pose, emap, params)
    if d.size == 0:
        return params.truncate_px, 0.0, 0.0
    near = d <= params.support_px
    return float(d.mean()), float(near.mean()), float(near[inner].mean()) if inner.any() else 0.0


def edge_costs(
    still: np.ndarray,
    box_mask: np.ndarray,
    params: EdgeFitParams,
    fit_params: BoxFitParams,
    weight: np.ndarray | None = None,
) -> tuple[EdgeMap, SilhouetteCost]:
    """What ``refine_with_edges`` matches a pose against, whatever its start: the image's edge
    map and the silhouette cost (arguments as there)."""
    box_mask = np.asarray(box_mask, bool)
    return edge_map(still, box_mask, params), silhouette_cost(box_mask, fit_params, weight)


def refine_with_edges(
    still: np.ndarray,
    box_mask: np.ndarray,
    start: BoxPose,
    params: EdgeFitParams | None = None,
    fit_params: BoxFitParams | None = None,
    weight: np.ndarray | None = None,
    costs: tuple[EdgeMap, SilhouetteCost] | None = None,
) -> EdgeFit:
    """Refine a silhouette fit on the image's edges.

    Args:
        still: (h, w, 3) uint8 RGB of the scene at any size of the frames' aspect, ideally
            ``frames.still_image`` of the frames.
        box_mask: (H, W) bool voted box mask.
        start: the silhouette fit's pose (full size).
        params: edge settings; fit_params: the silhouette fit's (its cost is kept).
        weight: (H, W) per-pixel mask trust, as for ``boxfit.fit_box``.
        costs: ``edge_costs`` of these inputs, when the caller refines several starts on them
            (``restarts``); made here when None.

    Returns:
        EdgeFit with the refined pose and its edge evidence.
    """
    params = params or EdgeFitParams()
    fit_params = fit_params or BoxFitParams()
    emap, sil = costs or edge_costs(still, box_mask, params, fit_params, weight)

    p0 = start.pitch_deg
    lo, hi = p0 - params.max_pitch_change_deg, min(p0 + params.max_pitch_change_deg,
                                                   params.max_pitch_deg)  # fmt: skip

    def cost_at(tau: float) -> Callable[[np.ndarray], float]:
        def cost(x: np.ndarray) -> float:
            if not lo <= x[0] <= hi:
                return 10.0  # (before the silhouette's cost, which would not change it)
            base = sil.cost(x)
            if base >= 2.0:
                return 10.0
            d, _ = chamfer(sil.pose_of(x), emap, params, tau)
            mean = float(d.mean()) if d.size else tau
            return mean / tau + params.silhouette_weight * base

        return cost

    step = np.array([3.0, 1.5, 3.0, 0.05, 0.01, 0.01, 0.08])
    # Coarse to fine: a wide truncation first, so that edges several pixels off still pull.
    x = sil.vector(start)
    for tau in params.coarse_px:
        x = _nelder_mead(cost_at(tau), x, step, params.coarse_iter, 1e-3, 1e-5).x
    fine = cost_at(params.truncate_px)
    res = _nelder_mead(fine, x, step, params.max_iter, 1e-3, 1e-5)
    for _ in range(params.restarts):
        again = _nelder_mead(fine, res.x, step * 0.5, params.restart_iter, *params.restart_tol)
        better = float(res.fun - again.fun)
        if again.fun < res.fun:
            res = again
        if better < 1e-4:
            break
    pose = sil.pose_of(res.x)
    iou = 1.0 - sil.cost(res.x) + fit_params.focal_prior_weight * float(res.x[6]) ** 2
    return EdgeFit(pose, iou, *edge_evidence(pose, emap, params))
