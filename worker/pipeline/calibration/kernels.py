"""The box fits' inner loops, compiled: a pose's edge cost and its silhouette's polygons.

The fits evaluate tens of thousands of poses per recording; per pose, ``boxedges.chamfer`` and
``boxfit._coverage`` make some twenty numpy calls each on arrays of a few hundred values: the
calls' overhead, not the arithmetic, was most of the calibration's time (issue 11: calibration
time). The functions here do the same per value in one compiled loop (numba, as ``umap``
already uses), with the numpy versions' arithmetic in its order, so that the two agree to
rounding (tests/calibration/test_speed_fit.py):

- ``chamfer_samples``: ``boxedges.chamfer_numpy`` (project, hide, look up the distance maps);
- ``face_quads``: the silhouette's six faces as the fixed-point polygons ``boxfit._coverage``
  fills, and the window they touch (``BoxPose.face_polygons``, then its rounding); the fill
  and its area average stay cv2's.

They are compiled on first use and cached under var/numba-cache, as ``embedding.import_umap``
does: compiling takes a few seconds once per machine (6.6 s at load 6); a new process then
imports numba and loads them in under a second (0.8 s at load 6), once.
"""

from __future__ import annotations

import functools
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from worker.pipeline.calibration.box import BoxPose

PoseValues = tuple[float, float, float, float, float, float, float]


def pose_values(pose: BoxPose) -> PoseValues:
    """A pose as the kernels take it: pitch, roll, yaw (degrees), distance (m), u, v, focal
    (px), in ``BoxPose``'s field order."""
    return (float(pose.pitch_deg), float(pose.roll_deg), float(pose.yaw_deg),
            float(pose.distance_m), float(pose.u), float(pose.v), float(pose.focal_px))  # fmt: skip


log = logging.getLogger(__name__)


def _pose_frame(
    pose: PoseValues,
    size: tuple[int, int],
    box_height: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A pose's camera-to-world rotation (3, 3), box axes (3, 3; rows ex, up, ez) and box
    centre (3,) metres: ``BoxPose.rotation`` (``camera.camera_to_world``), ``box_axes`` and
    ``box_center()``, as the kernels below need them."""
    w, h = size[0], size[1]
    p, r = math.radians(pose[0]), math.radians(pose[1])
    c, s = math.cos(-p), math.sin(-p)
    cr, sr = math.cos(r), math.sin(r)
    rot = np.array([[cr, -sr, 0.0], [c * sr, c * cr, -s], [s * sr, s * cr, c]])
    cy_, sy_ = math.cos(math.radians(pose[2])), math.sin(math.radians(pose[2]))
    axes = np.array([[cy_, 0.0, -sy_], [0.0, -1.0, 0.0], [sy_, 0.0, cy_]])
    f = pose[6]
    ray = np.array([(pose[4] - (w - 1) / 2) / f, (pose[5] - (h - 1) / 2) / f, 1.0])
    ray = ray / math.sqrt(ray[0] * ray[0] + ray[1] * ray[1] + ray[2] * ray[2])
    centre = np.empty(3)
    for j in range(3):
        centre[j] = pose[3] * (rot[j, 0] * ray[0] + rot[j, 1] * ray[1] + rot[j, 2] * ray[2])
    centre[1] += box_height / 2
    return rot, axes, centre


# The kernels call this name; ``compiled`` rebinds it to the compiled function before it
# compiles them (numba resolves a global when it compiles a function that calls it).
_pose_frame_c = _pose_frame


def _chamfer_samples(
    pose: PoseValues,
    size: tuple[int, int],
    box_height: float,
    local: np.ndarray,
    probes_right: np.ndarray,
    probes_left: np.ndarray,
    edge: np.ndarray,
    edge_dirs: np.ndarray,
    faces: np.ndarray,
    dist: np.ndarray,
    scale: float,
    tau: float,
    first_inner: int,
    out_d: np.ndarray,
    out_inner: np.ndarray,
) -> int:
    """Truncated oriented chamfer distance of each visible edge sample (the kernel's source).

    Args:
        pose, size: as for ``_face_quads``; box_height: ``box.BOX_HEIGHT_M``.
        local: (N, 3) edge samples, box coordinates (metres); probes_right, probes_left: (N, 3)
            their visibility probes for a camera right / left of the partition
            (``boxedges._probes``); edge: (N,) int64 edge index of each; edge_dirs: (E, 3)
            each edge's unit direction, box coordinates.
        faces: (6, 8) ``boxedges._FACES`` (normal axis, value, axis 1, lo, hi, axis 2, lo, hi).
        dist: (bins, h, w) float32 oriented distance maps (work pixels); scale: work pixels per
            pose pixel; tau: the truncation (work pixels).
        first_inner: edges from this index on are inside the box.
        out_d: (N,) float64, out_inner: (N,) bool: filled with the visible samples' distances
            and inner flags, in sample order.

    Returns:
        How many samples are visible (the filled length of ``out_d`` and ``out_inner``).
    """
    w, h = size[0], size[1]
    f = pose[6]
    rot, axes, centre = _pose_frame_c(pose, size, box_height)
    # boxedges._project_edges: the camera in box coordinates, box coords -> camera frame
    cam_box = np.empty(3)
    origin = np.empty(3)
    to_cam = np.empty((3, 3))
    for i in range(3):
        cam_box[i] = -centre[0] * axes[i, 0] + -centre[1] * axes[i, 1] + -centre[2] * axes[i, 2]
        origin[i] = centre[0] * rot[0, i] + centre[1] * rot[1, i] + centre[2] * rot[2, i]
        for j in range(3):
            to_cam[i, j] = axes[i, 0] * rot[0, j] + axes[i, 1] * rot[1, j] + axes[i, 2] * rot[2, j]
    probes = probes_right if math.copysign(1.0, cam_box[0]) > 0 else probes_left
    dirs_cam = np.empty((edge_dirs.shape[0], 3))
    for e in range(edge_dirs.shape[0]):
        for j in range(3):
            dirs_cam[e, j] = (edge_dirs[e, 0] * to_cam[0, j] + edge_dirs[e, 1] * to_cam[1, j]
                              + edge_dirs[e, 2] * to_cam[2, j])  # fmt: skip
    bins, mh, mw = dist.shape
    cx, cy = (w - 1) / 2, (h - 1) / 2
    m = 0
    for n in range(local.shape[0]):
        # hidden when the segment camera -> probe crosses a face (boxedges._hidden)
        hidden = False
        for k in range(faces.shape[0]):
            ax, a1, a2 = int(faces[k, 0]), int(faces[k, 2]), int(faces[k, 5])
            t = (faces[k, 1] - cam_box[ax]) / (probes[n, ax] - cam_box[ax])
            p1 = cam_box[a1] + t * (probes[n, a1] - cam_box[a1])
            p2 = cam_box[a2] + t * (probes[n, a2] - cam_box[a2])
            if (0 < t < 1 and faces[k, 3] <= p1 <= faces[k, 4]
                    and faces[k, 6] <= p2 <= faces[k, 7]):  # fmt: skip
                hidden = True
                break
        if hidden:
            continue
        c0 = origin[0] + (local[n, 0] * to_cam[0, 0] + local[n, 1] * to_cam[1, 0]
                          + local[n, 2] * to_cam[2, 0])  # fmt: skip
        c1 = origin[1] + (local[n, 0] * to_cam[0, 1] + local[n, 1] * to_cam[1, 1]
                          + local[n, 2] * to_cam[2, 1])  # fmt: skip
        c2 = origin[2] + (local[n, 0] * to_cam[0, 2] + local[n, 1] * to_cam[1, 2]
                          + local[n, 2] * to_cam[2, 2])  # fmt: skip
        if not c2 > 1e-3:
            continue  # behind the camera
        e = edge[n]
        q0 = c0 + 1e-3 * dirs_cam[e, 0]  # a millimetre along the edge: its image direction
        q1 = c1 + 1e-3 * dirs_cam[e, 1]
        q2 = c2 + 1e-3 * dirs_cam[e, 2]
        # boxedges._to_pixels, for the sample and that point
        u = (c0 * f + c2 * cx) / max(c2, 1e-6)
        v = (c1 * f + c2 * cy) / max(c2, 1e-6)
        ua = (q0 * f + q2 * cx) / max(q2, 1e-6)
        va = (q1 * f + q2 * cy) / max(q2, 1e-6)
        theta = math.atan2(va - v, ua - u) % math.pi
        px, py = u * scale, v * scale
        if px >= 0 and px < mw and py >= 0 and py < mh:
            x = min(max(px, 0.0), mw - 1.001)
            y = min(max(py, 0.0), mh - 1.001)
            x0, y0 = int(x), int(y)
            fx, fy = x - x0, y - y0
            b = math.floor(theta / math.pi * bins) % bins
            top = dist[b, y0, x0] * (1 - fx) + dist[b, y0, x0 + 1] * fx
            bottom = dist[b, y0 + 1, x0] * (1 - fx) + dist[b, y0 + 1, x0 + 1] * fx
            d = top * (1 - fy) + bottom * fy
            out_d[m] = min(d, tau)
        else:
            out_d[m] = tau  # outside the image: unsupported
        out_inner[m] = e >= first_inner
        m += 1
    return m


def _face_quads(
    pose: PoseValues,
    size: tuple[int, int],
    roi: tuple[int, int, int, int],
    supersample: int,
    face_local: np.ndarray,
    box_height: float,
    quads: np.ndarray,
    window: np.ndarray,
) -> bool:
    """The silhouette's faces as ``boxfit._coverage`` fills them (the kernel's source).

    Args:
        pose: pitch, roll, yaw (degrees), distance (m), u, v, focal (pixels), as ``BoxPose``;
            size: its image (W, H).
        roi: x0, y0, x1, y1 of the window rendered (pixels).
        supersample: the fill's factor.
        face_local: (6, 4, 3) ``box._FACE_LOCAL``; box_height: ``box.BOX_HEIGHT_M``.
        quads: (6, 4, 2) int32, filled with each face's corners in the fine grid of the
            window's part the faces touch, 1/16 pixel fixed point (``cv2.fillPoly(shift=4)``).
        window: (4,) int64, filled with that part: bx0, by0, bx1, by1 (roi pixels).

    Returns:
        False where nothing is drawn (the pose is behind or beside the camera, or off the roi).
    """
    w, h = size[0], size[1]
    f = pose[6]
    rot, axes, centre = _pose_frame_c(pose, size, box_height)
    half_w, half_h = (w - 1) / 2, (h - 1) / 2
    polys = np.empty((6, 4, 2))
    lo0 = lo1 = math.inf
    hi0 = hi1 = -math.inf
    for k in range(6):
        for q in range(4):
            world = np.empty(3)
            for j in range(3):
                world[j] = centre[j] + (face_local[k, q, 0] * axes[0, j]
                                        + face_local[k, q, 1] * axes[1, j]
                                        + face_local[k, q, 2] * axes[2, j])  # fmt: skip
            cam0 = world[0] * rot[0, 0] + world[1] * rot[1, 0] + world[2] * rot[2, 0]
            cam1 = world[0] * rot[0, 1] + world[1] * rot[1, 1] + world[2] * rot[2, 1]
            z = world[0] * rot[0, 2] + world[1] * rot[1, 2] + world[2] * rot[2, 2]
            x = (cam0 * f + z * half_w) / max(z, 1e-6) - roi[0]
            y = (cam1 * f + z * half_h) / max(z, 1e-6) - roi[1]
            if not (math.isfinite(x) and math.isfinite(y)):
                return False  # huge or NaN vertices: the box is behind or beside the camera
            polys[k, q, 0], polys[k, q, 1] = x, y
            lo0, lo1, hi0, hi1 = min(lo0, x), min(lo1, y), max(hi0, x), max(hi1, y)
    rw, rh = roi[2] - roi[0], roi[3] - roi[1]
    if max(-lo0, -lo1, hi0, hi1) > 8 * max(rw, rh, 1):
        return False
    bx0, by0 = max(math.floor(lo0) - 1, 0), max(math.floor(lo1) - 1, 0)
    bx1, by1 = min(math.ceil(hi0) + 2, rw), min(math.ceil(hi1) + 2, rh)
    if bx1 <= bx0 or by1 <= by0:
        return False
    window[0], window[1], window[2], window[3] = bx0, by0, bx1, by1
    for k in range(6):
        for q in range(4):
            quads[k, q, 0] = np.int32(np.rint(((polys[k, q, 0] - bx0 + 0.5) * supersample - 0.5)
                                              * 16))  # fmt: skip
            quads[k, q, 1] = np.int32(np.rint(((polys[k, q, 1] - by0 + 0.5) * supersample - 0.5)
                                              * 16))  # fmt: skip
    return True


@dataclass(frozen=True)
class Kernels:
    """The compiled functions (signatures as their sources' above)."""

    chamfer_samples: Any
    face_quads: Any


@functools.cache
def compiled() -> Kernels | None:
    """The kernels compiled with numba (cached under var/numba-cache); None, with a warning in
    the log, where numba cannot be imported (the callers then run their numpy versions: the
    same results, slower)."""
    os.environ.setdefault("NUMBA_CACHE_DIR", str(Path("var") / "numba-cache"))
    try:
        import numba
    except ImportError:  # pragma: no cover - numba comes with umap-learn
        log.warning("numba is not available: the box fits run their slower numpy versions")
        return None
    # error_model="numpy": a ray parallel to a face divides by zero to inf / NaN, as in numpy
    jit: Any = numba.njit(cache=True, nogil=True, error_model="numpy")
    global _pose_frame_c
    _pose_frame_c = jit(_pose_frame)
    return Kernels(jit(_chamfer_samples), jit(_face_quads))


def warm_up() -> None:
    """Compile the kernels (or load them from the cache) on a tiny rendered box, so that a
    worker pays it when it starts, not inside its first recording's calibration."""
    import cv2

    from worker.pipeline.calibration import boxfit
    from worker.pipeline.calibration.box import BoxPose
    from worker.pipeline.calibration.boxedges import EdgeFitParams, chamfer, edge_map

    if compiled() is None:
        return
    img = np.zeros((90, 160, 3), np.uint8)
    cv2.rectangle(img, (50, 30), (110, 65), (255, 255, 255), -1)
    params = EdgeFitParams()
    emap = edge_map(img, np.ones((90, 160), bool), params)
    pose = BoxPose(30.0, 2.0, 5.0, 0.9, 80.0, 48.0, 130.0, (160, 90))
    for tau in (None, 15.0):
        chamfer(pose, emap, params, tau)
    boxfit._coverage(pose, 1, (0, 0, 160, 90))
