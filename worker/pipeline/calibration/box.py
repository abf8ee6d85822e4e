"""The Box and Block Test box as geometry: its size, faces and corners, and a camera looking at it.

The BBT box (Mathiowetz 1985) is 53.7 × 25.4 × 8.5 cm with a central partition 15.2 cm high.
Frames are those of ``worker.pipeline.camera``: OpenCV camera axes (x right, y down,
z forward), world y down along gravity, world = camera_to_world(pitch, roll) @ camera. The table
is the plane y = 0 and the box stands on it with its front face towards the camera, turned by a
yaw about the vertical. All lengths are metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from worker.pipeline.camera import intrinsics

BOX_LENGTH_M = 0.537
BOX_WIDTH_M = 0.254
BOX_HEIGHT_M = 0.085
PARTITION_HEIGHT_M = 0.152
FLOOR_HEIGHT_M = 0.01

Face = tuple[str, np.ndarray, np.ndarray, np.ndarray]  # (name, origin, edge a, edge b)


def box_axes(yaw_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World directions (3,) of the box's length (ex), depth away from the camera (ez) and up."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return np.array([c, 0.0, -s]), np.array([s, 0.0, c]), np.array([0.0, -1.0, 0.0])


def box_faces(yaw_deg: float, center: np.ndarray) -> list[Face]:
    """The box's rectangles as (name, origin, edge a, edge b), each (3,) world metres.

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


_FACE_LOCAL = _face_local()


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
        o, a, b: (3,) the rectangle's origin and edges.

    Returns:
        (distance along dirs, inf where missed; s; t), each of shape dirs.shape[:-1].
    """
    n = np.cross(a, b)
    denom = dirs @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((o - origin) @ n) / denom
        q = origin + t[..., None] * dirs - o  # the hit, relative to the rectangle's origin
        pa = q @ a / (a @ a)
        pb = q @ b / (b @ b)
    ok = (t > 0) & (pa >= 0) & (pa <= 1) & (pb >= 0) & (pb <= 1) & np.isfinite(t)
    return np.where(ok, t, np.inf), pa, pb


def _camera_to_world(pitch_deg: float, roll_deg: float) -> np.ndarray:
    """``camera.camera_to_world`` (Rx(−pitch) @ Rz(roll)) as its nine entries."""
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    c, s = math.cos(-p), math.sin(-p)
    cr, sr = math.cos(r), math.sin(r)
    return np.array([[cr, -sr, 0.0], [c * sr, c * cr, -s], [s * sr, s * cr, c]])


def _centre(w: int, h: int) -> np.ndarray:
    """(2,) the principal point of ``camera.intrinsics`` for an image w × h."""
    return np.array([(w - 1) / 2, (h - 1) / 2])


@dataclass(frozen=True)
class BoxPose:
    """Camera and box: the unknowns the box fit solves for.

    Attributes:
        pitch_deg, roll_deg: camera orientation (``camera`` convention).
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
        """``camera.camera_to_world(pitch, roll)``, written out: the fits build thousands of
        poses, and the general 3 × 3 product costs more than the fill it feeds."""
        return _camera_to_world(self.pitch_deg, self.roll_deg)

    def box_center(self) -> np.ndarray:
        """(3,) world position of the box's bottom centre, camera at the origin."""
        w, h = self.size
        f = self.focal_px  # K's inverse applied by hand (principal point at the centre)
        ray = np.array([(self.u - (w - 1) / 2) / f, (self.v - (h - 1) / 2) / f, 1.0])
        mid = self.distance_m * (self.rotation @ (ray / math.sqrt(ray @ ray)))
        mid[1] += BOX_HEIGHT_M / 2
        return mid

    def project(self, world: np.ndarray) -> np.ndarray:
        """(N, 3) world metres -> (N, 2) pixels (camera at the world origin)."""
        cam = np.asarray(world, float) @ self.rotation
        z = cam[:, 2:3]  # K applied by hand (focal and centre), as cam @ K.T would
        uv = cam[:, :2] * self.focal_px + z * _centre(*self.size)
        return uv / np.maximum(z, 1e-6)

    def face_polygons(self) -> np.ndarray:
        """Each face's projected quadrilateral, (6, 4, 2) pixels, in ``box_faces`` order."""
        ex, ez, up = box_axes(self.yaw_deg)
        world = self.box_center() + _FACE_LOCAL @ np.stack([ex, up, ez])  # (6, 4, 3)
        return self.project(world.reshape(-1, 3)).reshape(6, 4, 2)

    def corners_px(self) -> np.ndarray:
        """(4, 2) top-rim corners in the image (front-left, front-right, back-right, back-left)."""
        return self.project(box_corners(self.yaw_deg, self.box_center()))
