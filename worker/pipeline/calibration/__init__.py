"""Stage 2, calibration: camera pitch and roll from the BBT box (DESIGN §3.2, paper §2.2).

Axes are those of ``worker.pipeline.kinematics``: OpenCV camera axes (x right, y down, z
forward), world y down along gravity, ``world = camera_to_world(pitch, roll) @ camera``; pitch is
the optical axis's tilt below the horizontal (positive = looking down), roll the rotation about
the optical axis (positive = camera turned clockwise seen from behind).

Methods (a name -> function registry, ``available_methods()``):

- ``auto``: the paper's algorithm with pluggable parts. A ``BoxSegmenter`` masks the box in
  sampled frames; the masks are filtered, voted and the best frame t* chosen
  (``masks.consensus``); a ``PointMapSource`` gives the point map of t*; the pitch is
  90° − the median of θ = atan2(n_z, −n_y) over the front face (``normals.estimate_pitch``).
  Defaults run on a CPU with nothing downloaded: the wood-colour segmenter and the known-box
  geometry point map (``geometry``). SegMAN and SAM 3D Objects plug in as ``segman`` and
  ``sam3d_objects`` (``backends``).
- ``marker``: a printed ArUco marker on the table or the box front (``marker``).
- ``corners``: four clicked top-rim corners (``corners``).
- ``setup``: a saved camera setup reused for a later recording (``setups``).

Every result is an ``analysis.Calibration`` whose ``details`` (JSON-serialisable) carry the best
frame, the box outline and the horizon line in image pixels, for the overlay on the recording
page.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from worker.pipeline.analysis import Calibration
from worker.pipeline.errors import CalibrationError

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".webp", ".tif", ".tiff"})
TIMELINE_FPS = 22.0  # frame indices refer to the pipeline's resampled timeline
ONE_FRAME_METHODS = frozenset({"corners", "setup"})  # these look at a single frame


@dataclass(frozen=True)
class SamplingParams:
    """Which frames calibration looks at (it runs once per recording, on a few frames).

    Attributes:
        max_frames: at most this many frames, spread evenly over the recording.
        max_fps: never more than this many frames per second.
    """

    max_frames: int = 30
    max_fps: float = 5.0


@dataclass(frozen=True)
class CalibrationParams:
    """Everything ``calibrate_video`` needs besides the file.

    Attributes:
        segmenter: box segmenter name (``masks.available_segmenters()``).
        segmenter_options: keyword options for its factory.
        point_map: point-map source name (``normals.available_point_map_sources()``).
        point_map_options: keyword options for its factory.
        consensus: the paper's mask filter (tau).
        sampling: which frames are used.
        focal_px: focal length if known (pixels at the frame's size), for corners and marker.
        min_confidence: below this an automatic result is flagged for manual calibration.
        consensus_px: masks are filtered and voted at this long side (pixels).
        agreement_full: a mask pixel on which this fraction of the kept frames agree gets full
            weight in the box fit; at 50 % agreement it gets none.
    """

    segmenter: str = "wood_color"
    segmenter_options: tuple[tuple[str, Any], ...] = ()
    point_map: str = "box_geometry"
    point_map_options: tuple[tuple[str, Any], ...] = ()
    consensus: Any = None  # masks.ConsensusParams; None = its defaults
    sampling: SamplingParams = field(default_factory=SamplingParams)
    focal_px: float | None = None
    min_confidence: float = 0.5
    consensus_px: int = 480
    agreement_full: float = 1.0


Frames = Sequence[tuple[int, np.ndarray]]
Method = Callable[..., Calibration]
_METHODS: dict[str, Method] = {}
_loaded = False


def register_method(name: str, fn: Method) -> None:
    """Make ``calibrate_frames(..., method=name)`` call ``fn(frames, params, **options)``."""
    _METHODS[name] = fn


def available_methods() -> list[str]:
    _load_builtins()
    return sorted(_METHODS)


def _load_builtins() -> None:
    """Register the built-in segmenters, point-map sources and methods (once)."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    from worker.pipeline.calibration import backends, geometry
    from worker.pipeline.calibration.masks import register_segmenter
    from worker.pipeline.calibration.normals import register_point_map_source

    register_segmenter("wood_color", geometry.WoodColorSegmenter)
    register_point_map_source("box_geometry", geometry.BoxGeometryPointMap)
    backends.register_all()
    register_method("auto", auto_calibration)
    register_method("marker", marker_method)
    register_method("corners", corners_method)
    register_method("setup", setup_method)


# ---------------------------------------------------------------------------------------------
# Overlay geometry


def horizon_line(pitch_deg: float, roll_deg: float, focal_px: float, size: tuple[int, int]) -> list:
    """The horizon (vanishing line of horizontal planes) as two image points [[x, y], [x, y]].

    The line is l = K^-T · up_cam; its points at x = 0 and x = w − 1 are returned (they may lie
    outside the image when the camera looks steeply down). Empty when the line is vertical.
    """
    from worker.pipeline.calibration.geometry import intrinsics
    from worker.pipeline.calibration.normals import up_vector

    w, _ = size
    line = np.linalg.inv(intrinsics(focal_px, size)).T @ up_vector(pitch_deg, roll_deg)
    a, b, c = line
    if abs(b) < 1e-12:
        return []
    return [[0.0, round(float(-c / b), 1)], [float(w - 1), round(float(-(a * (w - 1) + c) / b), 1)]]


def _overlay(
    pitch: float, roll: float, focal: float, size: tuple[int, int], outline: np.ndarray | None
) -> dict[str, Any]:
    return {
        "image_size": [int(size[0]), int(size[1])],
        "focal_px": round(float(focal), 1),
        "horizon_px": horizon_line(pitch, roll, focal, size),
        "box_corners_px": [] if outline is None else np.round(outline, 1).tolist(),
    }


# ---------------------------------------------------------------------------------------------
# Methods


def _resize_mask(mask: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    import cv2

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
    import cv2

    from worker.pipeline.calibration.geometry import focal_from_hfov
    from worker.pipeline.calibration.masks import ConsensusParams, consensus, create_segmenter
    from worker.pipeline.calibration.normals import create_point_map_source, estimate_pitch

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
    # How much the kept frames agree with the vote at each pixel: where a hand often hid the
    # box the vote is a coin toss, and the fit should not lean on it.
    kept_boxes = np.asarray(masks, np.uint8)[con.kept] > 0
    agree = (kept_boxes == con.box).mean(axis=0)
    weight = np.clip((agree - 0.5) / (params.agreement_full - 0.5), 0.0, 1.0).astype(np.float32)
    weight = cv2.resize(weight, (w, h), interpolation=cv2.INTER_LINEAR)
    pm = source.point_map(best_rgb, _resize_mask(con.mask, (w, h)), weight)
    roll = float(pm.details.get("roll_deg", 0.0))
    pitch = estimate_pitch(pm.points, pm.front, roll)
    keep_frac = float(con.kept.mean())
    confidence = float(pm.confidence * min(1.0, keep_frac / 0.3))
    box = con.box
    area_frac = float(box.mean())
    cut = bool(box[0].any() or box[-1].any() or box[:, 0].any() or box[:, -1].any())
    if cut:
        confidence *= 0.5  # the box runs out of the frame: fewer edges constrain the fit
    if area_frac > 0.6:
        confidence = 0.0  # "box" fills the frame: the table or the wall was taken for it
    focal = float(pm.details.get("focal_px", focal_from_hfov(w)))
    outline = pm.details.get("box_corners_px")
    details = {
        "best_frame": int(index),
        "best_time_s": round(index / TIMELINE_FPS, 3),
        "frames_used": len(frames),
        "frames_kept": int(con.kept.sum()),
        "best_frame_iou": round(float(con.ious[con.best]), 4),
        "box_area_frac": round(area_frac, 4),
        "box_cut_by_frame": cut,
        "segmenter": seg.name,
        "point_map": source.name,
        "seconds": round(time.perf_counter() - t0, 3),
        **{k: v for k, v in pm.details.items() if k not in ("box_corners_px", "focal_px")},
        **_overlay(pitch, roll, focal, (w, h), None if outline is None else np.asarray(outline)),
    }
    return Calibration(pitch, roll, "auto", round(confidence, 3), details)


def marker_method(frames: Frames, params: CalibrationParams, **options: Any) -> Calibration:
    """Pitch and roll from a printed ArUco marker (options: ``marker.MarkerParams`` fields)."""
    from worker.pipeline.calibration.marker import MarkerParams, marker_calibration

    if params.focal_px is not None:
        options.setdefault("focal_px", params.focal_px)
    res = marker_calibration(frames, MarkerParams(**options))
    h, w = frames[0][1].shape[:2]
    found = len(res.frames_found) / max(res.frames_searched, 1)
    # Confident when seen often, big enough in the image and the planar pose is unambiguous. A
    # marker a few tens of pixels wide still gives the pitch (±1°) but hardly the roll: its
    # perspective distortion, which the roll rests on, is below a pixel.
    side = float(
        np.linalg.norm(np.roll(res.corners_px, -1, axis=0) - res.corners_px, axis=1).mean()
    )
    confidence = (min(1.0, found / 0.2) * float(np.clip((1.0 - res.ambiguity) / 0.5, 0.2, 1.0))
                  * min(1.0, side / 60.0))  # fmt: skip
    details = {
        "best_frame": int(res.frames_found[0]),
        "frames_used": res.frames_searched,
        "frames_found": len(res.frames_found),
        "marker_id": res.marker_id,
        "marker_corners_px": np.round(res.corners_px, 2).tolist(),
        "marker_side_px": round(side, 1),
        "reprojection_px": round(res.reprojection_px, 3),
        "pose_ambiguity": round(res.ambiguity, 3),
        **_overlay(res.pitch_deg, res.roll_deg, res.focal_px, (w, h), None),
    }
    return Calibration(res.pitch_deg, res.roll_deg, "marker", round(confidence, 3), details)


def corners_method(
    frames: Frames, params: CalibrationParams, corners: Sequence[float] | np.ndarray | None = None
) -> Calibration:
    """Pitch and roll from four clicked top-rim corners on the first of ``frames``."""
    from worker.pipeline.calibration.corners import calibrate_corners

    if corners is None:
        raise CalibrationError("Manual calibration needs the four box corners (x1,y1,...,x4,y4).")
    if not frames:
        raise CalibrationError("No frame to calibrate on.")
    index, rgb = frames[0]
    h, w = rgb.shape[:2]
    res = calibrate_corners(np.asarray(corners, float).reshape(-1, 2), (w, h), params.focal_px)
    confidence = 1.0 if res.focal_source != "prior" else 0.7
    details = {
        "best_frame": int(index),
        "focal_source": res.focal_source,
        "reprojection_px": round(res.reprojection_px, 3),
        **_overlay(res.pitch_deg, res.roll_deg, res.focal_px, (w, h), res.corners_px),
    }
    return Calibration(res.pitch_deg, res.roll_deg, "corners", confidence, details)


def setup_method(frames: Frames, params: CalibrationParams, setup: Any = None) -> Calibration:
    """A saved camera setup (a ``setups.CameraSetup`` or the path of its JSON file)."""
    from worker.pipeline.calibration.setups import CameraSetup, load_setup, setup_to_calibration

    if setup is None:
        raise CalibrationError("Name the saved camera setup to use.")
    if not isinstance(setup, CameraSetup):
        setup = load_setup(setup)
    size = (frames[0][1].shape[1], frames[0][1].shape[0]) if frames else None
    return setup_to_calibration(setup, size)


# ---------------------------------------------------------------------------------------------
# Entry points


def calibrate_frames(
    frames: Frames,
    method: str = "auto",
    params: CalibrationParams | None = None,
    **options: Any,
) -> Calibration:
    """Calibrate from frames already in memory.

    Args:
        frames: (timeline index, (H, W, 3) uint8 RGB) pairs of one static camera.
        method: a registered method name ("auto", "marker", "corners").
        params: backends and thresholds.
        **options: method options (``corners=`` for "corners", marker settings for "marker").

    Raises:
        CalibrationError: unknown method, or the method cannot calibrate these frames.
    """
    _load_builtins()
    try:
        fn = _METHODS[method]
    except KeyError:
        raise CalibrationError(
            f"Unknown calibration method {method!r}; use one of {', '.join(sorted(_METHODS))}."
        ) from None
    return fn(frames, params or CalibrationParams(), **options)


def sample_indices(duration_s: float, sampling: SamplingParams) -> list[int]:
    """Timeline frame indices (22 fps) to calibrate on: evenly spread, at most max_frames."""
    total = max(1, math.floor(duration_s * TIMELINE_FPS)) if math.isfinite(duration_s) else 1
    n = max(1, min(sampling.max_frames, math.ceil(duration_s * sampling.max_fps), total))
    return sorted({min(total - 1, round((i + 0.5) * total / n)) for i in range(n)})


def read_frames(
    path: str | Path, info: Any, sampling: SamplingParams
) -> list[tuple[int, np.ndarray]]:
    """Decode the sampled frames of a recording (``info`` = ``video.probe(path)``).

    Decodes once, front to back, keeping only the sampled frames (the stream is decoded at the
    sampling rate through ``video.iter_frames``).
    """
    from worker.pipeline import video

    wanted = sample_indices(info.duration_s, sampling)
    step = max(1, round(TIMELINE_FPS * (info.duration_s / max(len(wanted), 1))))
    rate = TIMELINE_FPS / step
    vparams = video.VideoParams(fps=rate, min_duration_s=0.0, max_duration_s=max(
        info.duration_s + 5.0, 1.0) if math.isfinite(info.duration_s) else 3600.0)  # fmt: skip
    out: list[tuple[int, np.ndarray]] = []
    for frame in video.iter_frames(path, info, vparams):
        out.append((round(frame.time_s * TIMELINE_FPS), frame.rgb))
        if len(out) >= sampling.max_frames:
            break
    return out


def read_frame(path: str | Path, info: Any, index: int) -> list[tuple[int, np.ndarray]]:
    """The timeline frame ``index`` (22 fps) of a recording, as a one-frame list.

    Raises:
        CalibrationError: the recording has no such frame.
    """
    from worker.pipeline import video

    vparams = video.VideoParams(min_duration_s=0.0, max_duration_s=1e9)
    frame = next(video.iter_frames(path, info, vparams, index, index + 1), None)
    if frame is None:
        raise CalibrationError(f"The recording has no frame {index}.")
    return [(frame.index, frame.rgb)]


def read_image(path: str | Path) -> list[tuple[int, np.ndarray]]:
    """A still photo as a one-frame recording."""
    import cv2

    from worker.pipeline.errors import NotAVideoError

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise NotAVideoError(f"The image {Path(path).name} could not be read.")
    return [(0, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))]


def calibrate_video(
    path: str | Path,
    info: Any = None,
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
        frame_index: for the one-frame methods (corners, setup), the timeline frame (22 fps) the
            corners were clicked on; default the first.
        **options: method options, e.g. ``corners=[x1, y1, ..., x4, y4]``.

    Returns:
        analysis.Calibration with JSON-serialisable ``details``.

    Raises:
        VideoError subclasses for unreadable files; CalibrationError when calibration fails.
    """
    params = params or CalibrationParams()
    path = Path(path)
    if path.suffix.lower() in IMAGE_SUFFIXES:
        frames = read_image(path)
    else:
        from worker.pipeline import video

        info = info or video.probe(path, video.VideoParams(min_duration_s=0.0))
        if method in ONE_FRAME_METHODS:
            frames = read_frame(path, info, frame_index or 0)
        else:
            frames = read_frames(path, info, params.sampling)
    return calibrate_frames(frames, method, params, **options)


AUTOMATIC_METHODS = ("auto", "marker")  # the box first; a printed marker if the box is not found


def calibrate_automatically(
    path: str | Path, info: Any = None, params: CalibrationParams | None = None
) -> Calibration:
    """The calibration a recording gets when nobody chose one: each of AUTOMATIC_METHODS in
    turn, the first that succeeds (a low-confidence result is returned, and flagged later).

    Raises:
        CalibrationError: with the box method's reason, when every method fails.
    """
    reasons: dict[str, str] = {}
    for method in AUTOMATIC_METHODS:
        try:
            return calibrate_video(path, info, method, params)
        except CalibrationError as exc:
            reasons[method] = exc.reason
    raise CalibrationError(reasons[AUTOMATIC_METHODS[0]])
