"""Point maps (paper §2.2): the PointMapSource Protocol, its registry and the default source.

A point-map source gives, for the best frame t* and the stabilised mask, the camera-frame point
seen at every pixel (OpenCV axes: x right, y down, z forward); ``normals`` turns it into the
pitch. The default, ``box_geometry``, needs no learned depth: it fits the known box model to the
mask (``boxfit``) and ray-casts the fitted model. SAM 3D Objects plugs in as ``sam3d_objects``
(``backends``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from worker.pipeline.calibration.box import (
    BOX_HEIGHT_M,
    BoxPose,
    box_axes,
    box_corners,
    box_faces,
    ray_hits,
)
from worker.pipeline.calibration.boxedges import EdgeFitParams, refine_with_edges
from worker.pipeline.calibration.boxfit import BoxFit, BoxFitParams, Roi, fit_box, fit_confidence
from worker.pipeline.calibration.masks import FRONT, REST
from worker.pipeline.calibration.wood import WoodColorParams, looks_like_table, segment_wood
from worker.pipeline.errors import CalibrationError
from worker.pipeline.registry import Registry


@dataclass(frozen=True)
class PointMap:
    """A point map for one frame.

    Attributes:
        points: (H, W, 3) camera-frame points (OpenCV axes); NaN where unknown (a source may
            fill only a window around what the pitch is read from: ``front``'s bounding box
            and the next row and column).
        front: (H, W) bool, the box's front-face pixels to take the median over.
        confidence: in [0, 1], how much the source trusts its map.
        details: JSON-serialisable extras (e.g. a fitted pose, focal length).
        model_mask: (H, W) uint8 3-class mask the source itself sees (a fitted model, over the
            window of ``points``), or None.
    """

    points: np.ndarray
    front: np.ndarray
    confidence: float = 1.0
    details: dict[str, Any] = field(default_factory=dict)
    model_mask: np.ndarray | None = None


def _pose_list(pose: BoxPose) -> list[float]:
    p = pose
    values = (p.pitch_deg, p.roll_deg, p.yaw_deg, p.distance_m, p.u, p.v, p.focal_px)
    return [round(float(v), 4) for v in values]


class PointMapSource(Protocol):
    """Gives a point map for the best frame and the stabilised mask."""

    name: str

    def point_map(
        self,
        rgb: np.ndarray,
        mask: np.ndarray,
        weight: np.ndarray | None = None,
        still: np.ndarray | None = None,
    ) -> PointMap:
        """(H, W, 3) uint8 RGB and (H, W) uint8 3-class mask -> PointMap.

        ``weight`` (H, W) in [0, 1], optional: how far each mask pixel can be trusted (the
        frames' agreement there); ``still`` (h, w, 3) uint8, optional: the frames' median at
        a smaller size of the same aspect (``frames.still_image``: the moving arm gone); a
        source may ignore either.
        """
        ...


@functools.cache
def _load_builtins() -> None:
    from worker.pipeline.calibration.backends.sam3d_objects import Sam3dObjectsPointMap

    register_point_map_source("box_geometry", BoxGeometryPointMap)
    register_point_map_source("sam3d_objects", Sam3dObjectsPointMap)


SOURCES: Registry[PointMapSource] = Registry("point-map source", CalibrationError, _load_builtins)
register_point_map_source = SOURCES.register
available_point_map_sources = SOURCES.names
create_point_map_source = SOURCES.create


def raycast(pose: BoxPose, roi: Roi | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast the box model.

    Args:
        pose: camera and box.
        roi: (x0, y0, x1, y1) pixel window to cast (default: the whole image).

    Returns:
        (points (H, W, 3) float32 camera frame metres, NaN off the box; mask (H, W) uint8
        3-class).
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
    # float32: a full-size float64 map alone costs a few tenths of a second to allocate, and
    # its precision (1e-7 m at a metre) is far below the box's noise.
    points = np.full((h, w, 3), np.nan, np.float32)
    mask = np.zeros((h, w), np.uint8)
    hit = np.isfinite(best)
    pts = np.where(hit[..., None], cam_dirs * best[..., None], np.nan)
    points[y0:y1, x0:x1] = pts
    mask[y0:y1, x0:x1] = label
    return points, mask


def _front_window(pose: BoxPose, roi: Roi) -> Roi:
    """The part of ``roi`` (x0, y0, x1, y1 pixels) where the model's front face can be hit, and
    the next row and column: the projected face's bounding box, with two pixels of margin for
    rounding (a ray hits the face only inside its projection); ``roi`` itself when the face is
    not wholly in front of the camera."""
    up = box_axes(pose.yaw_deg)[2]
    quad = box_corners(pose.yaw_deg, pose.box_center())[:2]  # front-left, front-right (top)
    quad = np.vstack([quad, quad - BOX_HEIGHT_M * up])  # and their feet
    cam = quad @ pose.rotation
    if not (np.isfinite(cam).all() and (cam[:, 2] > 1e-6).all()):
        return roi
    px = pose.project(quad)
    lo, hi = np.floor(px.min(axis=0)).astype(int) - 2, np.ceil(px.max(axis=0)).astype(int) + 3
    x0, y0 = max(roi[0], int(lo[0])), max(roi[1], int(lo[1]))
    x1, y1 = min(roi[2], int(hi[0])), min(roi[3], int(hi[1]))
    return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else roi


class BoxGeometryPointMap:
    """Point map of the fitted known-size box model (no learned depth)."""

    name = "box_geometry"

    def __init__(
        self, params: BoxFitParams | None = None, edges: EdgeFitParams | None = EdgeFitParams()
    ) -> None:
        self.params = params or BoxFitParams()
        self.edges = edges  # None: the silhouette fit alone

    def point_map(
        self,
        rgb: np.ndarray,
        mask: np.ndarray,
        weight: np.ndarray | None = None,
        still: np.ndarray | None = None,
    ) -> PointMap:
        """(H, W, 3) RGB, (H, W) 3-class mask -> PointMap of the fitted box.

        The silhouette fit (``boxfit``) is refined on the image's edges (``boxedges``; on
        ``still`` when given, else on ``rgb``) unless ``edges`` is None. The front-face mask is
        the mask's own class 1 where it has one, else the fitted model's front face within the
        box mask. ``weight`` (H, W) in [0, 1] down-weights uncertain mask pixels in the fit.
        """
        mask = np.asarray(mask)
        # Refined on edges, the confidence rests on the edges, not on the silhouette's pitch
        # profile: skip the profile (a sixth of the fit's time), and the edges do the fine
        # work: a rougher silhouette fit starts them.
        params = self.params
        if self.edges is not None:
            params = replace(params, profile_iter=0, max_iter=self.edges.start_max_iter,
                             restarts=self.edges.start_restarts)  # fmt: skip
        fit = fit_box(mask > 0, params, weight)
        silhouette = fit.pose  # the edges start from it (and so do ``restarts``)
        edge: dict[str, float] = {}
        if self.edges is not None:
            image = np.asarray(rgb) if still is None else np.asarray(still)
            ef = refine_with_edges(image, mask > 0, fit.pose, self.edges, self.params, weight)
            fit = BoxFit(ef.pose, ef.iou)
            edge = {"edge_chamfer_px": round(ef.chamfer_px, 3),
                    "edge_support": round(ef.support, 3),
                    "edge_inner_support": round(ef.inner_support, 3)}  # fmt: skip
        h, w = mask.shape
        # The pitch is read over the front face only (``normals.estimate_pitch``: its bounding
        # box and the next row and column, for the forward differences): only a window around
        # it is cast, under half the box's (issue 11: calibration time).
        front = mask == FRONT
        seen_front = bool(front.any())
        if seen_front:
            rows, cols = np.flatnonzero(front.any(axis=1)), np.flatnonzero(front.any(axis=0))
            roi = (int(cols[0]), int(rows[0]), min(int(cols[-1]) + 2, w),
                   min(int(rows[-1]) + 2, h))  # fmt: skip
        else:
            ys, xs = np.nonzero(mask > 0)
            pad = 4
            roi = _front_window(fit.pose, (max(int(xs.min()) - pad, 0), max(int(ys.min()) - pad, 0),
                                           min(int(xs.max()) + pad + 1, w),
                                           min(int(ys.max()) + pad + 1, h)))  # fmt: skip
        points, model_mask = raycast(fit.pose, roi)
        if not seen_front:  # the model's front face where the mask has the box
            front = (model_mask == FRONT) & (mask > 0)
        # Whether the colour prior takes the table for the box on this frame (the mask is then
        # the learned one; it can be elsewhere too, where the two disagree: wood.prefer_learned).
        # The trust rule's ramp reads it (automatic.support_ramp): a table's grain is all edges.
        wood = WoodColorParams()
        learned = looks_like_table(segment_wood(np.asarray(rgb), wood) > 0, wood)
        return PointMap(
            points=points,
            front=front,
            confidence=fit_confidence(fit.iou),
            details={
                "fit_iou": round(fit.iou, 4),
                "colour_prior_took_table": learned,
                "focal_px": round(fit.pose.focal_px, 1),
                **(
                    {}
                    if math.isnan(fit.pitch_tolerance_deg)
                    else {"pitch_tolerance_deg": round(min(fit.pitch_tolerance_deg, 99.0), 3)}
                ),
                "fit_pitch_deg": round(fit.pose.pitch_deg, 3),
                "silhouette_pitch_deg": round(silhouette.pitch_deg, 3),
                **edge,
                "roll_deg": round(fit.pose.roll_deg, 3),
                "yaw_deg": round(fit.pose.yaw_deg, 3),
                # the whole fitted pose (pitch, roll, yaw, distance m, u, v px, focal px), so
                # that the box's silhouette can be redrawn (benches compare it to the truth)
                "box_pose": _pose_list(fit.pose),
                # and the silhouette fit the edges started from (``restarts`` begins there)
                **({} if self.edges is None else {"silhouette_pose": _pose_list(silhouette)}),
                "box_corners_px": np.round(fit.pose.corners_px(), 1).tolist(),
            },
            model_mask=model_mask,
        )
