"""Synthetic Box and Block Test scenes with known camera pitch and roll (for tests and benches).

The camera follows ``worker.pipeline.camera`` exactly: OpenCV camera axes (x right, y down,
z forward), world axes (x right, y down along gravity, z horizontal forward), and
``world = camera_to_world(pitch, roll) @ camera``. The table is the plane y = 0 (above it is
y < 0); the box (53.7 × 25.4 × 8.5 cm, central partition 15.2 cm) stands on it, turned by a
small yaw about the vertical. Pixels are ray-cast (pixel centres at integer coordinates, as in
``cv2.projectPoints``), so the ground-truth 3-class mask (0 background, 1 front face, 2 rest of
box, occluders ignored) is exact. The patient's arm and hand are painted over the box per frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from worker.pipeline.calibration.box import (
    BOX_HEIGHT_M,
    BOX_LENGTH_M,
    BOX_WIDTH_M,
    FLOOR_HEIGHT_M,
    box_axes,
    box_corners,
    box_faces,
    ray_hits,
)
from worker.pipeline.calibration.scene_extras import (
    WIDE_TABLES,
    WIDE_WOOD,
    cast_shadow,
    distort,
    distort_points,
    paint_clutter,
)
from worker.pipeline.camera import camera_to_world, focal_from_hfov, intrinsics

_WOOD = ((196, 150, 100), (210, 170, 120), (185, 135, 85), (220, 180, 130), (175, 130, 90))
_TABLES = ((235, 235, 230), (120, 120, 125), (40, 40, 45), (70, 110, 160), (80, 130, 90),
           (200, 205, 215), (150, 60, 60))  # fmt: skip
_WALLS = ((225, 222, 215), (190, 200, 210), (160, 160, 150), (230, 215, 190))
_SLEEVES = ((40, 60, 120), (30, 30, 30), (150, 30, 40), (90, 110, 90), (200, 200, 200))
_SKIN = ((224, 172, 140), (198, 134, 100), (141, 85, 60), (240, 200, 170))
_CUBES = ((200, 30, 30), (30, 60, 190), (30, 150, 60), (230, 200, 30))


@dataclass(frozen=True)
class SceneParams:
    """Ranges the random scenes are drawn from.

    Attributes:
        size: (width, height) pixels.
        pitch_deg, roll_deg, hfov_deg, yaw_deg: uniform ranges (degrees).
        box_width_frac: box length as a fraction of the image width.
        box_u_frac, box_v_frac: where the box centre falls in the image (fractions).
        min_elevation_deg: the box is always seen at least this far from above.
        occluders: whether to paint the patient's arms and hands.
        noise_sigma: pixel noise (grey levels).
        camera_effects: white balance, exposure, vignetting and JPEG compression per scene.
    """

    size: tuple[int, int] = (640, 360)
    pitch_deg: tuple[float, float] = (0.0, 45.0)
    roll_deg: tuple[float, float] = (-10.0, 10.0)
    hfov_deg: tuple[float, float] = (50.0, 80.0)
    yaw_deg: tuple[float, float] = (-12.0, 12.0)
    box_width_frac: tuple[float, float] = (0.35, 0.6)
    box_u_frac: tuple[float, float] = (0.4, 0.6)
    box_v_frac: tuple[float, float] = (0.5, 0.72)
    min_elevation_deg: float = 12.0
    occluders: bool = True
    noise_sigma: float = 3.0
    camera_effects: bool = True
    wide: bool = False
    clutter: int = 0
    shadow: bool = False
    distortion_k1: tuple[float, float] = (0.0, 0.0)


# The wider world the trust threshold is measured on (``bench/bench_calibration_trust.py``):
# steeper cameras, wooden tables, other woods, clutter, hard shadows, partial views and phone
# lens distortion. Its extras come from their own random stream, so a seed's default scene is
# unchanged.
WIDE = SceneParams(
    pitch_deg=(0.0, 60.0), box_width_frac=(0.3, 0.75), box_u_frac=(0.3, 0.7),
    box_v_frac=(0.45, 0.8), wide=True, clutter=4, shadow=True, distortion_k1=(-0.12, 0.05),
)  # fmt: skip


@dataclass(frozen=True)
class Camera:
    """A pinhole camera in the world frame.

    Attributes:
        pitch_deg, roll_deg: orientation (``camera`` convention).
        focal_px: focal length (pixels); the principal point is the image centre.
        center: (3,) camera position in world metres.
        size: (width, height) pixels.
    """

    pitch_deg: float
    roll_deg: float
    focal_px: float
    center: tuple[float, float, float]
    size: tuple[int, int]

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) world = R @ camera."""
        return camera_to_world(self.pitch_deg, self.roll_deg)

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the usual name of the intrinsic matrix
        return intrinsics(self.focal_px, self.size)

    def project(self, points_world: np.ndarray) -> np.ndarray:
        """(N, 3) world metres -> (N, 2) pixels."""
        cam = (np.asarray(points_world, float) - np.asarray(self.center)) @ self.rotation
        uvw = cam @ self.K.T
        return uvw[:, :2] / uvw[:, 2:3]


@dataclass(frozen=True)
class Scene:
    """One rendered scene.

    Attributes:
        frames: list of (H, W, 3) uint8 RGB images (same camera, the arm moving).
        mask: (H, W) uint8 ground truth, 0 background, 1 front face, 2 rest of box.
        camera: the camera (its pitch and roll are the answer).
        yaw_deg: the box's turn about the vertical.
        box_center: (3,) world position of the box's bottom centre.
        corners_px: (4, 2) top-rim corners in the image: front-left, front-right, back-right,
            back-left (left/right in the box's own frame).
        table_rgb: the table's base colour (benches split results by it: a wooden table is
            the colour segmenter's classic confusion).
    """

    frames: list[np.ndarray]
    mask: np.ndarray
    camera: Camera
    yaw_deg: float
    box_center: tuple[float, float, float]
    corners_px: np.ndarray
    table_rgb: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _rays(camera: Camera) -> np.ndarray:
    w, h = camera.size
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    pix = np.stack([u, v, np.ones_like(u)], axis=-1)
    cam = pix @ np.linalg.inv(camera.K).T
    return cam @ camera.rotation.T  # (H, W, 3) world directions


def sample_camera(
    rng: np.random.Generator, params: SceneParams
) -> tuple[Camera, float, np.ndarray]:
    """Draw a camera and box placement; returns (camera, yaw_deg, box bottom centre)."""
    w, h = params.size
    while True:
        pitch = rng.uniform(*params.pitch_deg)
        roll = rng.uniform(*params.roll_deg)
        hfov = rng.uniform(*params.hfov_deg)
        focal = focal_from_hfov(w, hfov)
        u = rng.uniform(*params.box_u_frac) * w
        v = rng.uniform(*params.box_v_frac) * h
        rot = camera_to_world(pitch, roll)
        ray = rot @ np.linalg.inv(intrinsics(focal, (w, h))) @ np.array([u, v, 1.0])
        ray /= np.linalg.norm(ray)
        elevation = math.degrees(math.asin(ray[1]))
        if elevation >= params.min_elevation_deg:
            break
    dist = BOX_LENGTH_M * focal / (rng.uniform(*params.box_width_frac) * w)
    target = np.array([0.0, -BOX_HEIGHT_M / 2, 0.0])
    center = target - dist * ray
    yaw = rng.uniform(*params.yaw_deg)
    cam = Camera(pitch, roll, focal, (float(center[0]), float(center[1]), float(center[2])), (w, h))
    return cam, yaw, np.zeros(3)


def _wood(shape: tuple[int, ...], coord: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    phase = rng.uniform(0, 2 * np.pi)
    freq = rng.uniform(60, 140)
    return 1.0 + 0.06 * np.sin(freq * coord + phase + 3 * np.sin(7 * coord)).reshape(shape)


def render_background(
    camera: Camera,
    yaw_deg: float,
    center: np.ndarray,
    rng: np.random.Generator,
    extras: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[float, float, float]]:
    """Ray-cast table, wall, torso and box.

    Returns:
        (rgb (H, W, 3) float 0..255, mask (H, W) uint8 3-class, floor_hit (H, W) bool,
        the table's base colour RGB).
    """
    w, h = camera.size
    d = _rays(camera)
    c = np.asarray(camera.center)
    light = np.array([rng.uniform(-0.6, 0.6), -1.0, rng.uniform(-0.8, 0.2)])
    light /= np.linalg.norm(light)
    ambient = rng.uniform(0.45, 0.65)

    # Wall everywhere, table where the ray meets y = 0 within 2.5 m.
    wall = np.array(_WALLS[rng.integers(len(_WALLS))], float)
    rgb = (
        np.broadcast_to(wall, (h, w, 3)).astype(float)
        * (0.9 + 0.1 * (np.arange(h) / h))[:, None, None]
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        t_table = -c[1] / d[..., 1]
    pt = c + t_table[..., None] * d
    on_table = (t_table > 0) & (np.hypot(pt[..., 0], pt[..., 2] - 0.3) < 2.5)
    table = np.array(_TABLES[rng.integers(len(_TABLES))], float)
    if extras is not None:
        table = np.array(WIDE_TABLES[extras.integers(len(WIDE_TABLES))], float)
    grain = 1.0 + 0.04 * np.sin(25 * pt[..., 0] + 4 * np.sin(3 * pt[..., 2]))
    table_lit = ambient + (1 - ambient) * max(-light[1], 0.0)
    rgb = np.where(on_table[..., None], table * (table_lit * grain)[..., None], rgb)

    # The patient's torso behind the box (background).
    torso_c = camera.project(np.array([[0.0, -0.35, 0.45]]))[0]
    torso_r = camera.project(np.array([[0.22, -0.35, 0.45]]))[0]
    rx = max(abs(torso_r[0] - torso_c[0]), 10)
    shirt = np.array(_SLEEVES[rng.integers(len(_SLEEVES))], float)
    torso = np.zeros((h, w), np.uint8)
    centre, axes = (int(torso_c[0]), int(torso_c[1])), (int(rx), int(1.6 * rx))
    cv2.ellipse(torso, centre, axes, 0, 0, 360, (255,), -1)
    rgb = np.where(torso[..., None] > 0, shirt * 0.8, rgb)

    # The box.
    wood = np.array(_WOOD[rng.integers(len(_WOOD))], float)
    if extras is not None:
        wood = np.array(WIDE_WOOD[extras.integers(len(WIDE_WOOD))], float)
    best = np.full((h, w), np.inf)
    mask = np.zeros((h, w), np.uint8)
    floor_hit = np.zeros((h, w), bool)
    for name, o, a, b in box_faces(yaw_deg, center):
        t, pa, pb = ray_hits(c, d, o, a, b)
        closer = t < best
        if not closer.any():
            continue
        best = np.where(closer, t, best)
        n = np.cross(a, b)
        n /= np.linalg.norm(n)
        facing = np.sign(-(d @ n))  # +1 where the ray sees the side n points to
        lit = ambient + (1 - ambient) * np.clip((facing[..., None] * n) @ -light, 0, 1)
        tone = _wood((h, w), pa if name != "partition" else pb, rng)
        if name in ("back", "left", "right", "front", "partition"):
            tone = tone * np.where(facing < 0, 0.85, 1.0)  # inner sides sit in shade
        col = wood * (lit * tone)[..., None]
        rgb = np.where(closer[..., None], col, rgb)
        outer_front = (name == "front") & (facing > 0) if name == "front" else np.zeros_like(closer)
        label = np.where(outer_front, 1, 2).astype(np.uint8)
        mask = np.where(closer, label, mask)
        floor_hit = np.where(closer, name == "floor", floor_hit)
    return rgb, mask, floor_hit, (float(table[0]), float(table[1]), float(table[2]))


def _paint_cubes(
    rgb: np.ndarray, camera: Camera, yaw_deg: float, floor_hit: np.ndarray, rng: np.random.Generator
) -> None:
    ex, ez, _ = box_axes(yaw_deg)
    layer = np.zeros(rgb.shape, np.uint8)
    cover = np.zeros(rgb.shape[:2], np.uint8)
    for _ in range(int(rng.integers(10, 40))):
        x = rng.uniform(-BOX_LENGTH_M / 2 + 0.02, -0.02)  # the cubes start in one compartment
        z = rng.uniform(-BOX_WIDTH_M / 2 + 0.02, BOX_WIDTH_M / 2 - 0.02)
        base = x * ex + z * ez + np.array([0.0, -FLOOR_HEIGHT_M - 0.025, 0.0])
        sq = np.array([base + 0.0125 * (i * ex + j * ez) for i, j in ((-1, -1), (1, -1), (1, 1),
                                                                      (-1, 1))])  # fmt: skip
        px = camera.project(sq).astype(np.int32)
        col = _CUBES[rng.integers(len(_CUBES))]
        cv2.fillConvexPoly(layer, px, col)
        cv2.fillConvexPoly(cover, px, (255,))
    sel = (cover > 0) & floor_hit
    rgb[sel] = layer[sel]


def paint_arm(rgb: np.ndarray, box_px: np.ndarray, rng: np.random.Generator, phase: float) -> None:
    """Paint a sleeve from the top of the image to a hand over the box (in place)."""
    h, w = rgb.shape[:2]
    (x0, y0), (x1, y1) = box_px.min(axis=0), box_px.max(axis=0)
    side = rng.choice([-1, 1])
    hx = x0 + (x1 - x0) * (0.5 + 0.45 * math.sin(phase + rng.uniform(0, 0.5)))
    hy = y0 + (y1 - y0) * rng.uniform(0.0, 0.9)
    shoulder = (w / 2 + side * rng.uniform(0.05, 0.2) * w, rng.uniform(-0.1, 0.15) * h)
    thick = int(max(6, rng.uniform(0.04, 0.07) * w))
    sleeve = _SLEEVES[rng.integers(len(_SLEEVES))]
    skin = _SKIN[rng.integers(len(_SKIN))]
    wrist = (shoulder[0] + 0.8 * (hx - shoulder[0]), shoulder[1] + 0.8 * (hy - shoulder[1]))
    cv2.line(rgb, (int(shoulder[0]), int(shoulder[1])), (int(wrist[0]), int(wrist[1])), sleeve,
             thick)  # fmt: skip
    cv2.line(rgb, (int(wrist[0]), int(wrist[1])), (int(hx), int(hy)), skin, int(thick * 0.8))
    cv2.ellipse(rgb, (int(hx), int(hy)), (int(thick * 0.7), int(thick * 0.55)),
                rng.uniform(0, 180), 0, 360, skin, -1)  # fmt: skip


def render_scene(
    seed: int, params: SceneParams | None = None, n_frames: int = 1, arms: int = 1
) -> Scene:
    """Render one random scene (deterministic in ``seed``).

    Args:
        seed: random seed.
        params: parameter ranges.
        n_frames: frames of the same camera with the arm(s) moving.
        arms: how many arms to paint per frame (0 = none).

    Returns:
        Scene with ``frames`` (n_frames × (H, W, 3) uint8) and the ground truth.
    """
    params = params or SceneParams()
    rng = np.random.default_rng(seed)
    extras = np.random.default_rng([seed, 7919]) if params.wide else None
    camera, yaw, center = sample_camera(rng, params)
    base, mask, floor_hit, table_rgb = render_background(camera, yaw, center, rng, extras)
    if extras is not None:
        paint_clutter(base, camera, mask, params.clutter, extras)
        if params.shadow:
            cast_shadow(base, extras)
    base = np.clip(base, 0, 255).astype(np.uint8)
    _paint_cubes(base, camera, yaw, floor_hit, rng)
    corners_px = camera.project(box_corners(yaw, center))
    # The phone's own processing: white balance, exposure, vignetting, compression.
    h, w = mask.shape
    gains, quality, vignette = np.ones(3), 100, np.ones((h, w, 1))
    if params.camera_effects:
        gains = rng.uniform(0.9, 1.1, 3) * rng.uniform(0.8, 1.15)
        yy, xx = np.mgrid[0:h, 0:w]
        r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
        vignette = (1.0 - rng.uniform(0.0, 0.25) * r2)[..., None]
        quality = int(rng.integers(60, 93))
    frames = []
    for k in range(n_frames):
        img = base.copy()
        if params.occluders:
            for _ in range(arms):
                paint_arm(img, corners_px, rng, phase=2 * math.pi * k / max(n_frames, 1))
        noisy = img.astype(float) * gains + rng.normal(0, params.noise_sigma, img.shape)
        out = cv2.GaussianBlur(np.clip(noisy * vignette, 0, 255).astype(np.uint8), (3, 3), 0.7)
        if quality < 100:
            _, buf = cv2.imencode(".jpg", out[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
            out = np.ascontiguousarray(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1])
        frames.append(out)
    k1 = extras.uniform(*params.distortion_k1) if extras is not None else 0.0
    if k1:
        frames = [distort(f, k1) for f in frames]
        mask = distort(mask, k1, cv2.INTER_NEAREST)
        corners_px = distort_points(corners_px, k1, (w, h))
    return Scene(frames, mask, camera, yaw, (0.0, 0.0, 0.0), corners_px, table_rgb)
