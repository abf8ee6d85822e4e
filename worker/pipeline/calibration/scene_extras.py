"""The wider world of ``scenes.WIDE``: palettes, clutter, hard shadows and phone lens distortion.

Used by ``scenes.render_scene`` when ``SceneParams.wide`` is set (synthetic scenes, for tests
and benches); every function draws from the random stream it is given.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from worker.pipeline.calibration.scenes import Camera

# ``SceneParams.wide``: wooden and pale tables (a wooden table is the colour segmenter's classic
# confusion), light and dark box woods and varnishes, clutter and cardboard boxes.
WIDE_TABLES = ((170, 120, 75), (205, 165, 115), (120, 80, 50), (235, 235, 230), (150, 150, 150),
                (60, 90, 140), (190, 140, 90))  # fmt: skip
WIDE_WOOD = ((230, 200, 150), (196, 150, 100), (160, 105, 60), (215, 170, 110), (140, 90, 55))
_CLUTTER = ((180, 140, 95), (220, 60, 40), (240, 240, 240), (40, 40, 40), (60, 120, 200))


def paint_clutter(
    rgb: np.ndarray, camera: Camera, mask: np.ndarray, n: int, rng: np.random.Generator
) -> None:
    """Boxes and objects on the table beside the BBT box (in place; never over the box)."""
    for _ in range(int(rng.integers(0, n + 1))):
        side = rng.choice([-1.0, 1.0])
        x, z = side * rng.uniform(0.4, 0.8), rng.uniform(-0.25, 0.35)
        sx, sz, sy = rng.uniform(0.08, 0.3), rng.uniform(0.06, 0.2), rng.uniform(0.03, 0.3)
        top = np.array([[x - sx, -sy, z - sz], [x + sx, -sy, z - sz], [x + sx, -sy, z + sz],
                        [x - sx, -sy, z + sz]])  # fmt: skip
        bottom = top * [1.0, 0.0, 1.0]
        px = camera.project(np.vstack([top, bottom]))
        if not np.isfinite(px).all() or np.abs(px).max() > 1e4:
            continue
        hull = cv2.convexHull(px.astype(np.float32)).astype(np.int32)
        col = np.array(_CLUTTER[rng.integers(len(_CLUTTER))], float) * rng.uniform(0.7, 1.0)
        layer = np.zeros(mask.shape, np.uint8)
        cv2.fillConvexPoly(layer, hull, (255,))
        sel = (layer > 0) & (mask == 0)
        rgb[sel] = col


def cast_shadow(rgb: np.ndarray, rng: np.random.Generator) -> None:
    """Darken one side of a random straight edge (a hard shadow across the scene, in place)."""
    h, w = rgb.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w]
    angle = rng.uniform(0, np.pi)
    offset = rng.uniform(-0.3, 0.3) * max(w, h)
    side = (xx - w / 2) * np.cos(angle) + (yy - h / 2) * np.sin(angle) > offset
    rgb[side] *= rng.uniform(0.45, 0.75)


def distort(img: np.ndarray, k1: float, interp: int = cv2.INTER_LINEAR) -> np.ndarray:
    """Radial lens distortion x_d = x (1 + k1 r²), r in half-diagonal units (k1 < 0: barrel)."""
    h, w = img.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    cx, cy, norm = (w - 1) / 2, (h - 1) / 2, math.hypot(w / 2, h / 2)
    # The output pixel at distorted position d shows the undistorted point u with d = u (1 +
    # k1 |u|²); one fixed-point step inverts it well enough for |k1| <= 0.15.
    dx, dy = (xx - cx) / norm, (yy - cy) / norm
    r2 = dx * dx + dy * dy
    ux, uy = dx / (1 + k1 * r2), dy / (1 + k1 * r2)
    r2 = ux * ux + uy * uy
    ux, uy = dx / (1 + k1 * r2), dy / (1 + k1 * r2)
    mx, my = (ux * norm + cx).astype(np.float32), (uy * norm + cy).astype(np.float32)
    return cv2.remap(img, mx, my, interp, borderMode=cv2.BORDER_REPLICATE)


def distort_points(pts: np.ndarray, k1: float, size: tuple[int, int]) -> np.ndarray:
    """(N, 2) undistorted pixels -> where ``distort`` puts them."""
    w, h = size
    c, norm = np.array([(w - 1) / 2, (h - 1) / 2]), math.hypot(w / 2, h / 2)
    u = (np.asarray(pts, float) - c) / norm
    return c + u * (1 + k1 * (u**2).sum(axis=1, keepdims=True)) * norm
