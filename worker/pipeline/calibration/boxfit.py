"""Box fit: the known box model's silhouette fitted to the stabilised box mask.

The box's size and shape are known (``box``), so its mask constrains the camera: the fit
solves for camera pitch, roll, the box's yaw, distance, image position and the focal length
(with a weak field-of-view prior) by maximising the soft IoU of the model's rendered silhouette
with the mask. ``pointmap`` ray-casts the fitted model into the point map the pitch is read from.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import OptimizeResult, minimize

from worker.pipeline.calibration import kernels
from worker.pipeline.calibration.box import _FACE_LOCAL, BOX_HEIGHT_M, BOX_LENGTH_M, BoxPose
from worker.pipeline.camera import DEFAULT_HFOV_DEG, focal_from_hfov
from worker.pipeline.errors import CalibrationError

log = logging.getLogger(__name__)

Roi = tuple[int, int, int, int]  # (x0, y0, x1, y1) pixels, end exclusive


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
        scout_first_iter, scout_keep: every scouting search first runs this many iterations;
            only the ``scout_keep`` best of them go on to ``scout_iter`` (a third fewer
            evaluations). Measured on the tuning scenes (seeds 0-119, 6 frames, the edge
            refinement after it, confidence proxy >= 0.5): 67 vs 68 of 120 confident, median
            |pitch error| 0.43 vs 0.54°, p95 1.65 vs 2.24°, max 3.2 vs 13.9°.
        refine_best: how many of the best scouts are refined.
        max_iter: Nelder-Mead iterations per start.
        restarts: at most this many restarts of the search from its best point.
        supersample: silhouette anti-aliasing factor.
        profile_step_deg, profile_iter: the pitch profile (``BoxFit.pitch_tolerance_deg``):
            the fit is redone with the pitch held this far either side of the best one, the
            other unknowns free for this many Nelder-Mead iterations (0: no profile, the
            tolerance is NaN).
    """

    work_px: int = 200
    hfov_prior_deg: float = DEFAULT_HFOV_DEG
    focal_prior_weight: float = 0.02
    focal_px: float | None = None
    start_pitches_deg: tuple[float, ...] = (10.0, 32.0)
    start_yaws_deg: tuple[float, ...] = (-10.0, 0.0, 10.0)
    scout_iter: int = 150
    scout_first_iter: int = 75
    scout_keep: int = 2
    profile_step_deg: float = 3.0
    profile_iter: int = 120
    refine_best: int = 1
    max_iter: int = 700
    restarts: int = 4
    supersample: int = 3


# The pitch profile's yardstick: the pitch change that costs this much soft IoU (once the
# other unknowns have made up for it) is the pitch's tolerance. One IoU point is about what a
# mask's own noise moves the fit by.
PROFILE_IOU_LOSS = 0.01


@dataclass(frozen=True)
class BoxFit:
    """A fitted box: the pose, how well its silhouette matches the mask (soft IoU), and how
    sharply the mask pins the pitch down (``pitch_tolerance_deg``: the pitch change that loses
    ``PROFILE_IOU_LOSS`` of IoU when the other unknowns adapt; large = the mask fits many
    pitches, e.g. a steep camera that trades pitch for focal length)."""

    pose: BoxPose
    iou: float
    pitch_tolerance_deg: float = float("nan")


def _coverage(pose: BoxPose, supersample: int, roi: Roi) -> tuple[np.ndarray, int, int]:
    """The silhouette's coverage (uint8, 255 = covered) over the part of ``roi`` its faces
    touch: (coverage (h, w), x, y of its top-left corner within the roi).

    Only that window is filled and area-averaged (the rest of the roi is empty): the fit
    renders thousands of poses and the averaging costs in proportion to the area. The faces are
    shifted by whole pixels, so the window's pixels are those of the whole roi's render.
    """
    jit = kernels.compiled()
    if jit is not None:
        return _coverage_of(jit, kernels.pose_values(pose), pose.size, supersample, roi)
    x0, y0, x1, y1 = roi
    w, h = x1 - x0, y1 - y0
    polys = pose.face_polygons() - [x0, y0]
    lo, hi = polys.min(axis=(0, 1)), polys.max(axis=(0, 1))  # NaN anywhere shows in both
    # A pose that puts the box behind or beside the camera projects to huge or NaN vertices;
    # filling those takes minutes (and covers nothing real): render it empty.
    reach = max(-lo[0], -lo[1], hi[0], hi[1])
    if not math.isfinite(reach) or math.isnan(lo[0] + lo[1]) or reach > 8 * max(w, h, 1):
        return np.zeros((0, 0), np.uint8), 0, 0
    bx0, by0 = max(math.floor(lo[0]) - 1, 0), max(math.floor(lo[1]) - 1, 0)
    bx1, by1 = min(math.ceil(hi[0]) + 2, w), min(math.ceil(hi[1]) + 2, h)
    if bx1 <= bx0 or by1 <= by0:
        return np.zeros((0, 0), np.uint8), 0, 0
    ss = supersample
    fine = np.zeros(((by1 - by0) * ss, (bx1 - bx0) * ss), np.uint8)
    quads = np.round(((polys - [bx0, by0] + 0.5) * ss - 0.5) * 16).astype(np.int32)
    for pts in quads:
        cv2.fillPoly(fine, [pts], (255,), lineType=cv2.LINE_8, shift=4)
    if ss == 1:
        return fine, bx0, by0
    return cv2.resize(fine, (bx1 - bx0, by1 - by0), interpolation=cv2.INTER_AREA), bx0, by0


def _coverage_of(
    jit: kernels.Kernels,
    values: kernels.PoseValues,
    size: tuple[int, int],
    supersample: int,
    roi: Roi,
) -> tuple[np.ndarray, int, int]:
    """``_coverage`` with the polygons compiled (``kernels.face_quads``; the same fill, the
    polygons in a tenth of the time), of a pose given as its ``kernels.pose_values`` and
    image size: the fit's cost calls it without building the pose."""
    quads = np.empty((6, 4, 2), np.int32)
    window = np.empty(4, np.int64)
    if not jit.face_quads(values, size, roi, supersample, _FACE_LOCAL, BOX_HEIGHT_M, quads,
                          window):  # fmt: skip
        return np.zeros((0, 0), np.uint8), 0, 0
    bx0, by0, bx1, by1 = (int(v) for v in window)
    ss = supersample
    fine = np.zeros(((by1 - by0) * ss, (bx1 - bx0) * ss), np.uint8)
    for pts in quads:
        cv2.fillPoly(fine, [pts], (255,), lineType=cv2.LINE_8, shift=4)
    if ss == 1:
        return fine, bx0, by0
    return cv2.resize(fine, (bx1 - bx0, by1 - by0), interpolation=cv2.INTER_AREA), bx0, by0


def render_silhouette(pose: BoxPose, supersample: int = 4, roi: Roi | None = None) -> np.ndarray:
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
    roi = roi or (0, 0, *pose.size)
    out = np.zeros((roi[3] - roi[1], roi[2] - roi[0]), np.float32)
    cover, bx, by = _coverage(pose, supersample, roi)
    out[by : by + cover.shape[0], bx : bx + cover.shape[1]] = cover.astype(np.float32) / 255.0
    return out


@dataclass(frozen=True)
class _Target:
    """A target coverage (h, w) float32 and its per-pixel weight, set up for ``soft_iou``:
    the soft IoU of a silhouette that covers only a window of it, computed over that window
    (min + max = a + b, so the union needs only the window's sums and the target's total)."""

    scaled: np.ndarray  # target × 255, the silhouettes' scale
    weight: np.ndarray  # all ones when unweighted
    total: float  # Σ weight × target × 255

    @classmethod
    def of(cls, target: np.ndarray, weight: np.ndarray | None) -> _Target:
        wmap = np.ones_like(target) if weight is None else np.ascontiguousarray(weight, np.float32)
        scaled = np.ascontiguousarray(target * np.float32(255.0), np.float32)
        return cls(scaled, wmap, float(np.dot(scaled.ravel(), wmap.ravel())))

    def soft_iou(self, cover: np.ndarray, bx: int, by: int) -> float:
        """Soft IoU with a uint8 coverage window whose corner is at (bx, by)."""
        h, w = cover.shape
        if h == 0 or w == 0:
            return 0.0
        a = cover.astype(np.float32)
        t = self.scaled[by : by + h, bx : bx + w]
        wt = self.weight[by : by + h, bx : bx + w]
        inter = float(np.vdot(np.minimum(a, t), wt))
        union = float(np.vdot(a, wt)) + self.total - inter
        return inter / union if union > 0 else 0.0


def _nelder_mead(
    cost: Callable[[np.ndarray], float],
    x: np.ndarray,
    step: np.ndarray,
    maxiter: int,
    xatol: float,
    fatol: float,
) -> OptimizeResult:
    simplex = np.vstack([x, x + np.diag(step)])
    return minimize(cost, x, method="Nelder-Mead",
                    options={"maxiter": maxiter, "xatol": xatol, "fatol": fatol,
                             "initial_simplex": simplex})  # fmt: skip


def _continue_nelder_mead(
    cost: Callable[[np.ndarray], float],
    res: OptimizeResult,
    maxiter: int,
    xatol: float,
    fatol: float,
) -> OptimizeResult:
    """Run a finished search ``maxiter`` more iterations from its final simplex: the same
    search as one run for the sum (its vertices' costs are reused, not recomputed)."""
    simplex, values = res.final_simplex
    known = {v.tobytes(): float(f) for v, f in zip(simplex, values, strict=True)}

    def cached(x: np.ndarray) -> float:
        f = known.pop(np.asarray(x, float).tobytes(), None)
        return cost(x) if f is None else f

    more = minimize(cached, simplex[0], method="Nelder-Mead",
                    options={"maxiter": maxiter, "xatol": xatol, "fatol": fatol,
                             "initial_simplex": simplex})  # fmt: skip
    more.nit += res.nit
    return more


def _scout(
    cost: Callable[[np.ndarray], float], starts: list[np.ndarray], step: np.ndarray,
    params: BoxFitParams,
) -> list[OptimizeResult]:  # fmt: skip
    """The scouting searches, best first. Every start runs ``scout_first_iter`` iterations;
    only the ``scout_keep`` best go on to ``scout_iter`` (the others are left behind, in
    their order): most starts are plainly worse long before they finish."""
    first = min(params.scout_first_iter, params.scout_iter)
    runs = sorted((_nelder_mead(cost, s, step, first, 1e-3, 1e-5) for s in starts),
                  key=lambda r: float(r.fun))  # fmt: skip
    if first < params.scout_iter:
        more = params.scout_iter - first
        ahead = [_continue_nelder_mead(cost, r, more, 1e-3, 1e-5)
                 for r in runs[: params.scout_keep]]  # fmt: skip
        runs = sorted(ahead, key=lambda r: float(r.fun)) + runs[params.scout_keep :]
    return runs


@dataclass(frozen=True)
class SilhouetteCost:
    """The silhouette fit's objective over the pose vector x.

    x = (pitch °, roll °, yaw °, log distance m, u / W, v / H, log(focal / prior focal)).
    ``cost(x)`` = 1 − weighted soft IoU with the mask + the focal prior (2 outside the search
    box); ``pose_of(x)`` the full-size pose; ``prior_focal_px`` the focal x[6] is relative to.
    """

    cost: Callable[[np.ndarray], float]
    pose_of: Callable[[np.ndarray], BoxPose]
    prior_focal_px: float
    fixed_focal: bool

    def vector(self, pose: BoxPose) -> np.ndarray:
        """The x of a full-size pose (inverse of ``pose_of``)."""
        w, h = pose.size
        f = 0.0 if self.fixed_focal else math.log(pose.focal_px / self.prior_focal_px)
        return np.array([pose.pitch_deg, pose.roll_deg, pose.yaw_deg, math.log(pose.distance_m),
                         pose.u / w, pose.v / h, f])  # fmt: skip


def silhouette_cost(
    box_mask: np.ndarray, params: BoxFitParams, weight: np.ndarray | None = None
) -> SilhouetteCost:
    """The objective ``fit_box`` minimises (and ``boxedges`` keeps in its own).

    Args:
        box_mask: (H, W) bool box mask with at least one pixel.
        params: fit settings (``work_px``, focal prior, supersampling).
        weight: (H, W) trust in each mask pixel, [0, 1]; None = all 1.
    """
    h, w = box_mask.shape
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
    scored = _Target.of(target, wmap)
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
        # the pose at the working size straight from x (as pose_of(x), scaled)
        f = f0 * math.exp(x[6]) if params.focal_px is None else f0
        values = (float(x[0]), float(x[1]), float(x[2]), math.exp(x[3]),
                  (float(x[4]) * w + 0.5) * sx - 0.5, (float(x[5]) * h + 0.5) * sy - 0.5,
                  f * sx)  # fmt: skip
        jit = kernels.compiled()
        if jit is not None:  # the same coverage, without building the pose
            cover = _coverage_of(jit, values, small_size, params.supersample, roi)
        else:
            cover = _coverage(BoxPose(*values, small_size), params.supersample, roi)
        fit = scored.soft_iou(*cover)
        return 1.0 - fit + params.focal_prior_weight * float(x[6]) ** 2

    return SilhouetteCost(cost, pose_of, f0, params.focal_px is not None)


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
    problem = silhouette_cost(box_mask, params, weight)
    cost, pose_of, f0 = problem.cost, problem.pose_of, problem.prior_focal_px

    # Start: centre of the mask's bounding box; distance from its width at the prior focal.
    x0, x1, y0, y1 = xs.min(), xs.max(), ys.min(), ys.max()
    width_px = max(x1 - x0, 4)
    dist0 = BOX_LENGTH_M * f0 / width_px
    centre = ((x0 + x1) / 2 / w, (y0 + 0.6 * (y1 - y0)) / h)
    wide = np.array([8.0, 4.0, 8.0, 0.15, 0.03, 0.03, 0.2])
    # Scout from a few pitch × yaw starts (roll and yaw trade off, and Nelder-Mead settles in
    # the nearest dip), then refine the most promising ones.
    starts = [np.array([p0, 0.0, y0_, math.log(dist0), *centre, 0.0])
              for p0 in params.start_pitches_deg for y0_ in params.start_yaws_deg]  # fmt: skip
    scouts = _scout(cost, starts, wide, params)
    best: OptimizeResult | None = None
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
    assert best is not None  # refine_best >= 1 and there is at least one start
    pose = pose_of(best.x)
    fit_iou = 1.0 - float(best.fun) + params.focal_prior_weight * float(best.x[6]) ** 2
    tolerance = _pitch_tolerance(cost, best.x, float(best.fun), params)
    log.debug("box fit: pitch %.2f roll %.2f yaw %.2f f %.0f iou %.3f tol %.2f", pose.pitch_deg,
              pose.roll_deg, pose.yaw_deg, pose.focal_px, fit_iou, tolerance)  # fmt: skip
    return BoxFit(pose, fit_iou, tolerance)


def _pitch_tolerance(
    cost: Callable[[np.ndarray], float], x: np.ndarray, best: float, params: BoxFitParams
) -> float:
    """The pitch change (degrees) that loses ``PROFILE_IOU_LOSS`` once the rest re-fits.

    The profile cost is taken at ± ``profile_step_deg`` and read as a parabola; a profile that
    finds a better fit than the optimum (several minima) gives infinity.
    """
    if params.profile_iter <= 0:
        return float("nan")  # not asked for (e.g. the edges judge the pitch instead)
    d = params.profile_step_deg
    rises = []
    for sign in (1.0, -1.0):
        pitch = float(x[0]) + sign * d

        def fixed(y: np.ndarray, pitch: float = pitch) -> float:
            return cost(np.concatenate([[pitch], y]))

        step = np.array([1.5, 3.0, 0.05, 0.01, 0.01, 0.08])
        res = _nelder_mead(fixed, x[1:].copy(), step, params.profile_iter, 1e-3, 1e-6)
        rises.append(float(res.fun) - best)
    rise = float(np.mean(rises))
    if min(rises) < -1e-4 or rise <= 1e-9:
        return float("inf")
    return d * math.sqrt(PROFILE_IOU_LOSS / rise)


def fit_confidence(fit_iou: float) -> float:
    """Map a silhouette soft IoU to a confidence in [0, 1] (0.85 -> 0, 0.97 -> 1)."""
    return float(np.clip((fit_iou - 0.85) / 0.12, 0.0, 1.0))
