"""Point map -> surface normals -> camera pitch (paper §2.2).

Camera frame (OpenCV, as everywhere in the pipeline): x right, y down, z forward. A point map
P (H, W, 3) gives, at P[u, v] (u the row, v the column, as the paper indexes P ∈ R^{H×W×3}),
the camera-frame point seen there (any unit). Normals come from forward differences along the
image grid, N = (Δv × Δu) / (‖Δv × Δu‖ + 1e-9) with Δu = P[u+1, v] − P[u, v] (down a column)
and Δv = P[u, v+1] − P[u, v] (along a row); for a surface facing the camera this is the normal
pointing away from the camera (into the box's front face): the plane z = 1 gives (0, 0, 1).
The per-pixel angle is θ = atan2(n_z, −n_y). For a camera pitched down by p
(``camera.camera_to_world``) the front face's inward normal is (0, −sin p, cos p), so
θ = 90° − p and the camera pitch is p = 90° − median θ.
"""

from __future__ import annotations

import math

import numpy as np

from worker.pipeline.camera import camera_to_world
from worker.pipeline.errors import CalibrationError

EPS = 1e-9


def surface_normals(points: np.ndarray) -> np.ndarray:
    """Per-pixel unit normals by forward finite differences.

    Args:
        points: (H, W, 3) camera-frame point map.

    Returns:
        (H, W, 3) normals N = (Δv × Δu) / (‖Δv × Δu‖ + 1e-9); the last row and column (where a
        forward difference is undefined) and pixels next to NaN points are NaN.

    Example:
        >>> P = np.dstack(np.meshgrid(np.arange(3.0), np.arange(3.0)) + [np.ones((3, 3))])
        >>> surface_normals(P)[0, 0]  # the plane z = 1 facing the camera
        array([0., 0., 1.])
    """
    p = np.asarray(points, dtype=float)
    if p.ndim != 3 or p.shape[2] != 3:
        raise ValueError(f"points must be (H, W, 3), got {p.shape}")
    out = np.full_like(p, np.nan)
    du = p[1:, :-1] - p[:-1, :-1]  # next row
    dv = p[:-1, 1:] - p[:-1, :-1]  # next column
    n = np.cross(dv, du)
    out[:-1, :-1] = n / (np.linalg.norm(n, axis=-1, keepdims=True) + EPS)
    return out


def pitch_angles(normals: np.ndarray) -> np.ndarray:
    """Per-pixel θ = atan2(n_z, −n_y) in degrees, (H, W, 3) -> (H, W)."""
    n = np.asarray(normals, dtype=float)
    return np.degrees(np.arctan2(n[..., 2], -n[..., 1]))


def unroll(normals: np.ndarray, roll_deg: float) -> np.ndarray:
    """Undo a camera roll on camera-frame vectors (..., 3): returns R_z(r) @ n.

    With ``world = R_x(-p) @ R_z(r) @ camera``, R_z(r) @ n is the vector in a camera that has
    the same pitch and no roll, where θ = 90° − p holds for any yaw of the box.
    """
    r = math.radians(roll_deg)
    rz = np.array([[math.cos(r), -math.sin(r), 0], [math.sin(r), math.cos(r), 0], [0, 0, 1]])
    return np.asarray(normals, float) @ rz.T


def estimate_pitch(points: np.ndarray, front_mask: np.ndarray, roll_deg: float = 0.0) -> float:
    """Camera pitch from a point map and the box's front-face mask (the paper's estimator).

    Args:
        points: (H, W, 3) camera-frame point map (OpenCV axes).
        front_mask: (H, W) bool front-face pixels.
        roll_deg: known camera roll to remove first (0 = the paper's formula unchanged).

    Returns:
        Pitch in degrees, positive = looking down: 90° − median θ over the front face.

    Raises:
        CalibrationError: no front-face pixel has a defined normal.
    """
    front = np.asarray(front_mask, bool)
    if front.shape != np.shape(points)[:2]:
        raise ValueError(f"front_mask {front.shape} does not match points {np.shape(points)}")
    if not front.any():
        raise CalibrationError("The box's front face could not be measured in the chosen frame.")
    # Only the front face's bounding box (plus the forward neighbours) is needed.
    rows, cols = np.nonzero(front.any(axis=1))[0], np.nonzero(front.any(axis=0))[0]
    r0, r1, c0, c1 = rows[0], rows[-1] + 2, cols[0], cols[-1] + 2
    n = surface_normals(np.asarray(points)[r0:r1, c0:c1])
    if roll_deg:
        n = unroll(n, roll_deg)
    theta = pitch_angles(n)[front[r0:r1, c0:c1]]
    theta = theta[np.isfinite(theta)]
    if theta.size == 0:
        raise CalibrationError("The box's front face could not be measured in the chosen frame.")
    return float(90.0 - np.median(theta))


def up_vector(pitch_deg: float, roll_deg: float) -> np.ndarray:
    """World "up" (0, −1, 0) in camera coordinates for a camera of this pitch and roll, (3,)."""
    return camera_to_world(pitch_deg, roll_deg).T @ np.array([0.0, -1.0, 0.0])


def pitch_roll_from_up(up_cam: np.ndarray) -> tuple[float, float]:
    """Invert ``up_vector``: a camera-frame up direction (3,) -> (pitch_deg, roll_deg).

    up_cam = (−sin r cos p, −cos r cos p, −sin p) for pitch p, roll r.
    """
    u = np.asarray(up_cam, float)
    norm = np.linalg.norm(u)
    if not np.isfinite(norm) or norm < EPS:
        raise CalibrationError("The up direction could not be measured.")
    u = u / norm
    pitch = math.degrees(math.asin(float(np.clip(-u[2], -1, 1))))
    roll = math.degrees(math.atan2(-u[0], -u[1]))
    return pitch, roll
