"""The four calibration methods behind a name -> function registry, and the two entry points.

- ``auto``: the paper's algorithm (masks -> consensus -> point map -> pitch from normals).
- ``marker``: a printed ArUco marker on the table or the box front (``marker``).
- ``corners``: four clicked top-rim corners on one frame (``corners``).
- ``setup``: a saved camera setup reused for a later recording (``setups``).

A method is ``fn(frames, params, **options) -> Calibration``; ``calibrate_frames`` runs one on
frames in memory, ``calibrate_video`` reads the frames it needs from a file first. Every result
carries the overlay (``overlay.overlay_details``) in its ``details``.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from worker.pipeline import video
from worker.pipeline.calibration.automatic import (
    AUTO_TRUST_CONFIDENCE,
    BOX_MAX_SPREAD_DEG,
    TOLERANCE_FULL_DEG,
    box_confidence,
    box_trust,
    corners_confidence,
    marker_confidence,
    marker_trust,
    needs_spread,
    support_ramp,
    verdict,
)
from worker.pipeline.calibration.corners import calibrate_corners
from worker.pipeline.calibration.frames import (
    IMAGE_SUFFIXES,
    Frames,
    SamplingParams,
    read_frame,
    read_frames,
    read_image,
    still_image,
)
from worker.pipeline.calibration.marker import MarkerParams, marker_calibration
from worker.pipeline.calibration.masks import (
    ConsensusParams,
    agreement_weight,
    consensus,
    create_segmenter,
    mask_agreement,
)
from worker.pipeline.calibration.normals import estimate_pitch
from worker.pipeline.calibration.overlay import overlay_details
from worker.pipeline.calibration.setups import SavedSetup, load_setup, setup_to_calibration
from worker.pipeline.camera import Calibration, focal_from_hfov
from worker.pipeline.errors import CalibrationError
from worker.pipeline.registry import Registry
from worker.pipeline.video import TIMELINE_FPS

ONE_FRAME_METHODS = frozenset({"corners", "setup"})  # these look at a single frame


@dataclass(frozen=True)
class CalibrationParams:
    """Everything ``calibrate_video`` needs besides the file.

    The confidence under which a result is flagged is ``camera.LOW_CONFIDENCE``.

    Attributes:
        segmenter: box segmenter name (``masks.available_segmenters()``).
        segmenter_options: keyword options for its factory.
        point_map: point-map source name (``pointmap.available_point_map_sources()``).
        point_map_options: keyword options for its factory.
        consensus: the paper's mask filter (tau); None = its defaults.
        sampling: which frames are used.
        focal_px: focal length if known (pixels at the frame's size), for corners and marker.
        consensus_px: masks are filtered and voted at this long side (pixels).
        agreement_full: a mask pixel on which this fraction of the kept frames agree gets full
            weight in the box fit; at 50 % agreement it gets none.
        still_px: long side of the kept frames' median handed to the point-map source (the
            box fit's edge refinement matches edges at this size).
    """

    segmenter: str = "wood_color"
    segmenter_options: tuple[tuple[str, Any], ...] = ()
    point_map: str = "box_geometry"
    point_map_options: tuple[tuple[str, Any], ...] = ()
    consensus: ConsensusParams | None = None
    sampling: SamplingParams = field(default_factory=SamplingParams)
    focal_px: float | None = None
    consensus_px: int = 480
    agreement_full: float = 1.0
    still_px: int = 640


def _resize_mask(mask: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(h, w) mask -> (H, W) for ``size`` = (W, H), nearest neighbour (labels stay labels)."""
    if (mask.shape[1], mask.shape[0]) == size:
        return mask
    return cv2.resize(mask, size, interpolation=cv2.INTER_NEAREST)


def auto_calibration(frames: Frames, params: CalibrationParams) -> Calibration:
    """The paper's pipeline on sampled frames: masks -> consensus -> point map -> pitch.

    Args:
        frames: (timeline index, (H, W, 3) uint8 RGB) pairs of one static camera.
        params: backends and thresholds.

    Returns:
        Calibration(method="auto"); roll from the point-map source when it measures one.

    Raises:
        CalibrationError: no box found consistently.
    """
    # Imported here so that scipy (the default source's box fit) loads only when this runs.
    from worker.pipeline.calibration.pointmap import create_point_map_source
    from worker.pipeline.calibration.restarts import edge_restarts, silhouette_shift

    if not frames:
        raise CalibrationError("No frames to calibrate from.")
    t0 = time.perf_counter()
    seg = create_segmenter(params.segmenter, **dict(params.segmenter_options))
    h, w = frames[0][1].shape[:2]
    # Filter and vote at a working resolution (the masks' detail is far below 1080p), then
    # bring the voted mask back to the frame's size for the point map.
    scale = min(1.0, params.consensus_px / max(h, w))
    small = (max(1, round(w * scale)), max(1, round(h * scale)))
    masks = [_resize_mask(seg.segment(rgb), small) for _, rgb in frames]
    con = consensus(masks, params.consensus or ConsensusParams())
    index, best_rgb = frames[con.best]
    source = create_point_map_source(params.point_map, **dict(params.point_map_options))
    agree = mask_agreement(masks, con)
    weight = agreement_weight(agree, params.agreement_full, (w, h))
    # The kept frames' median: the box's edges without the arm that moves over them.
    still = still_image([frames[i][1] for i in np.flatnonzero(con.kept)], params.still_px)
    full_mask = _resize_mask(con.mask, (w, h))
    pm = source.point_map(best_rgb, full_mask, weight, still)
    roll = float(pm.details.get("roll_deg", 0.0))
    pitch = estimate_pitch(pm.points, pm.front, roll)
    box = con.box
    area_frac = float(box.mean())
    cut = bool(box[0].any() or box[-1].any() or box[:, 0].any() or box[:, -1].any())
    tolerance = float(pm.details.get("pitch_tolerance_deg", TOLERANCE_FULL_DEG))
    support = pm.details.get("edge_support")
    learned = bool(pm.details.get("colour_prior_took_table", False))
    confidence = round(
        box_confidence(pm.confidence, float(con.kept.mean()), cut, area_frac, tolerance,
                       None if support is None else float(support), pitch, learned),
        3,
    )  # fmt: skip
    # The spread and the restarts can only rescue a low confidence: the estimate must pass
    # every other rule (frames kept, plausible camera), as if its confidence were full.
    others_ok = not box_trust(1.0, int(con.kept.sum()), len(frames), pitch, roll)
    spread = _borderline_spread(masks, con.kept, (w, h), confidence) if others_ok else None
    frame_spread = None if spread is None else spread[0]
    problems = box_trust(confidence, int(con.kept.sum()), len(frames), pitch, roll, frame_spread)
    restarts = None
    # the restarts may rescue a low confidence or refuse a confident estimate (``restarts``)
    if others_ok and (problems or confidence >= AUTO_TRUST_CONFIDENCE):
        restarts = edge_restarts(source, still, full_mask > 0, weight, pm.details, (w, h),
                                  confidence)  # fmt: skip
    if restarts is not None:
        problems = box_trust(confidence, int(con.kept.sum()), len(frames), pitch, roll,
                             frame_spread, restarts[0], silhouette_shift(pm.details))  # fmt: skip
    # a low-confidence estimate trusted on its single frames' or restarts' agreement says so
    steady = ""
    if frame_spread is not None and frame_spread <= BOX_MAX_SPREAD_DEG:
        steady = f"fits to single frames agree within {frame_spread:.1f}°"
    elif restarts is not None:
        n = len(restarts[1])
        steady = f"the edge fit, restarted {n} times, agrees within {restarts[0]:.1f}°"
    focal = float(pm.details.get("focal_px", focal_from_hfov(w)))
    outline = pm.details.get("box_corners_px")
    details = {
        "best_frame": int(index),
        "best_time_s": round(index / TIMELINE_FPS, 3),
        "frames_used": len(frames),
        "frames_kept": int(con.kept.sum()),
        "best_frame_iou": round(float(con.ious[con.best]), 4),
        "box_area_frac": round(area_frac, 4),
        # how well the kept frames agree: the worst frame's IoU with the vote, and the mean
        # per-pixel agreement inside the voted box (a hand over the rim lowers both)
        "kept_frame_iou_min": round(float(con.ious[con.kept].min()), 4) if con.kept.any() else 0.0,
        "mask_agreement": round(float(agree[box].mean()), 4) if box.any() else 0.0,
        "box_cut_by_frame": cut,
        **(
            {}
            if support is None
            else {"edge_support_ramp": list(support_ramp(pitch, area_frac, learned))}
        ),
        **(
            {}
            if spread is None
            else {"frame_pitch_spread_deg": round(spread[0], 2), "frame_pitches_deg": spread[1]}
        ),
        **(
            {}
            if restarts is None
            else {"restart_spread_deg": round(restarts[0], 2), "restart_pitches_deg": restarts[1]}
        ),
        "segmenter": seg.name,
        "point_map": source.name,
        "seconds": round(time.perf_counter() - t0, 3),
        **{k: v for k, v in pm.details.items() if k not in ("box_corners_px", "focal_px")},
        **overlay_details(
            pitch, roll, focal, (w, h), None if outline is None else np.asarray(outline)
        ),
        "reason": verdict("auto", problems, confidence, steady),
    }
    return Calibration(pitch, roll, "auto", confidence, details, trusted=not problems)


def _borderline_spread(
    masks: list[np.ndarray], kept: np.ndarray, size: tuple[int, int], confidence: float
) -> tuple[float, list[float]] | None:
    """(spread degrees, per-frame pitches) of a borderline estimate (``needs_spread``), from
    fits to single frames' masks (working size, fitted at the frame's ``size``); None where the
    confidence decides alone (it costs ~4 box fits). The caller checks the other rules."""
    if not needs_spread(confidence):
        return None
    from worker.pipeline.calibration.spread import frame_pitch_spread

    return frame_pitch_spread(masks, kept, size)


def marker_method(frames: Frames, params: CalibrationParams, **options: Any) -> Calibration:
    """Pitch and roll from a printed ArUco marker (options: ``marker.MarkerParams`` fields)."""
    if params.focal_px is not None:
        options.setdefault("focal_px", params.focal_px)
    res = marker_calibration(frames, MarkerParams(**options))
    h, w = frames[0][1].shape[:2]
    found = len(res.frames_found) / max(res.frames_searched, 1)
    side = float(
        np.linalg.norm(np.roll(res.corners_px, -1, axis=0) - res.corners_px, axis=1).mean()
    )
    confidence = round(marker_confidence(found, res.ambiguity, side), 3)
    # a spread needs two frames: one frame is not "consistent", it is unknown (None)
    spread = float(np.ptp(res.frame_pitches_deg)) if len(res.frame_pitches_deg) > 1 else None
    problems = marker_trust(len(res.frames_found), res.frames_searched, spread, res.ambiguity,
                            res.pitch_deg, res.roll_deg)  # fmt: skip
    details = {
        "best_frame": int(res.frames_found[0]),
        "frames_used": res.frames_searched,
        "frames_found": len(res.frames_found),
        "marker_id": res.marker_id,
        "marker_corners_px": np.round(res.corners_px, 2).tolist(),
        "marker_side_px": round(side, 1),
        "reprojection_px": round(res.reprojection_px, 3),
        "pose_ambiguity": round(res.ambiguity, 3),
        "frame_pitch_spread_deg": None if spread is None else round(spread, 2),
        **overlay_details(res.pitch_deg, res.roll_deg, res.focal_px, (w, h)),
        "reason": verdict("marker", problems, confidence),
    }
    return Calibration(
        res.pitch_deg, res.roll_deg, "marker", confidence, details, trusted=not problems
    )


def corners_method(
    frames: Frames, params: CalibrationParams, corners: Sequence[float] | np.ndarray | None = None
) -> Calibration:
    """Pitch and roll from four clicked top-rim corners on the first of ``frames``.

    ``corners``: 8 numbers x1, y1, ..., x4, y4 (or (4, 2)), pixels of that frame, any order.
    """
    if corners is None:
        raise CalibrationError("Manual calibration needs the four box corners (x1,y1,...,x4,y4).")
    if not frames:
        raise CalibrationError("No frame to calibrate on.")
    index, rgb = frames[0]
    h, w = rgb.shape[:2]
    res = calibrate_corners(np.asarray(corners, float).reshape(-1, 2), (w, h), params.focal_px)
    details = {
        "best_frame": int(index),
        "focal_source": res.focal_source,
        "reprojection_px": round(res.reprojection_px, 3),
        "rim_aspect": round(res.aspect, 3),
        **overlay_details(res.pitch_deg, res.roll_deg, res.focal_px, (w, h), res.corners_px),
        "reason": "Applied: from the box's four top-rim corners clicked on the frame.",
    }
    return Calibration(
        res.pitch_deg, res.roll_deg, "corners", corners_confidence(res.focal_source), details
    )


def setup_method(
    frames: Frames, params: CalibrationParams, setup: SavedSetup | str | Path | None = None
) -> Calibration:
    """A saved camera setup (a ``SavedSetup`` or the path of its JSON file), checked against the
    size of the first of ``frames``."""
    if setup is None:
        raise CalibrationError("Name the saved camera setup to use.")
    if not isinstance(setup, SavedSetup):
        setup = load_setup(setup)
    size = (frames[0][1].shape[1], frames[0][1].shape[0]) if frames else None
    return setup_to_calibration(setup, size)


@functools.cache
def _load_builtins() -> None:
    METHODS.register("auto", auto_calibration)
    METHODS.register("marker", marker_method)
    METHODS.register("corners", corners_method)
    METHODS.register("setup", setup_method)


# A method is called as fn(frames=..., params=..., **options); add one with METHODS.register.
METHODS: Registry[Calibration] = Registry("calibration method", CalibrationError, _load_builtins)


def calibrate_frames(
    frames: Frames,
    method: str = "auto",
    params: CalibrationParams | None = None,
    **options: Any,
) -> Calibration:
    """Calibrate from frames already in memory.

    Args:
        frames: (timeline index, (H, W, 3) uint8 RGB) pairs of one static camera.
        method: a registered method name ("auto", "marker", "corners", "setup").
        params: backends and thresholds.
        **options: method options (``corners=`` for "corners", marker settings for "marker",
            ``setup=`` for "setup").

    Raises:
        CalibrationError: unknown method, or the method cannot calibrate these frames.
    """
    return METHODS.create(method, frames=frames, params=params or CalibrationParams(), **options)


def calibrate_video(
    path: str | Path,
    info: video.MediaInfo | None = None,
    method: str = "auto",
    params: CalibrationParams | None = None,
    frame_index: int | None = None,
    **options: Any,
) -> Calibration:
    """Calibrate one recording (or a still image) on sampled frames.

    Args:
        path: video file, or an image (png/jpg/...).
        info: ``video.probe(path)`` result; probed here when None (videos only).
        method: "auto", "marker", "corners" or "setup" (any registered method).
        params: backends, thresholds and sampling.
        frame_index: for the one-frame methods (corners, setup), the timeline frame
            (``TIMELINE_FPS``) the corners were clicked on; default the first.
        **options: method options, e.g. ``corners=[x1, y1, ..., x4, y4]``.

    Returns:
        Calibration with JSON-serialisable ``details``.

    Raises:
        VideoError subclasses for unreadable files; CalibrationError when calibration fails.
    """
    params = params or CalibrationParams()
    path = Path(path)
    if path.suffix.lower() in IMAGE_SUFFIXES:
        frames = read_image(path)
    else:
        info = info or video.probe(path, video.VideoParams(min_duration_s=0.0))
        if method in ONE_FRAME_METHODS:
            frames = read_frame(path, info, frame_index or 0)
        else:
            frames = read_frames(path, info, params.sampling)
    return calibrate_frames(frames, method, params, **options)
