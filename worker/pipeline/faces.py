"""Faces blurred: find every face or head in a picture and blur it beyond recognition.

Three sources are combined, because each misses what another finds (measured on clinic
clips, issue 10): MediaPipe's full-range face detector (in the 0.10.21 wheel) finds frontal
faces, masked or not, but not strongly turned ones; OpenCV's Haar frontal and profile cascades
(``cv2.data.haarcascades``) find some turned faces; and a head box derived from a person's pose
keypoints (``head_box``) covers a head no detector sees (turned away, looking down, half
hidden). Every region is enlarged generously and pixelated to a few blocks across, then
smoothed, so no face detector (nor a person) can find a face there afterwards.

A false detection costs only a blurred patch; a missed face is a privacy failure, so the
thresholds lean towards blurring. Boxes are (x0, y0, x1, y1) in the image's pixels.
"""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

log = logging.getLogger(__name__)

Box = tuple[float, float, float, float]  # x0, y0, x1, y1 in pixels
MARKER_SUFFIX = ".faces-blurred"  # beside a stored image blurred after it was written


@dataclass(frozen=True)
class FaceBlurParams:
    """How faces are found and blurred.

    Attributes:
        enabled: blur at all (turning it off is an explicit admin choice: BBT_FACE_BLUR=0).
        mp_min_confidence: MediaPipe detections at or above this score count (its own default
            is 0.5; lower, because a false positive only blurs a patch).
        haar: also run the Haar frontal and profile cascades.
        haar_max_side: the cascades run on a copy shrunk to this long side (px); they are
            slow at full size (2-6 s per 720p-1080p frame) and faces in a BBT view are large.
        haar_min_neighbors: the cascades' acceptance threshold (OpenCV's default is 3).
        haar_scale: step between the cascades' search scales (1.2 takes half the time of
            OpenCV's 1.1 and found the same faces on the tuning frames).
        haar_min_face: smallest face side the cascades look for, as a fraction of the
            shrunk image's short side.
        grow: each face box is enlarged by this fraction of its size on every side (the
            detectors' boxes are tight: brow to chin; hair, ears and a turning head need more).
        blocks: the blurred region is pixelated to about this many blocks across its short
            side before smoothing (at 6, a Haar cascade still fired on the smooth blob of a
            tilted face: the coarse light-dark pattern of a face survives; at 4 it does not).
        verify: run ``recheck`` on the blurred picture (the overlays: after drawing).
        recheck_max_side: ``recheck``'s Haar cascade runs on a copy shrunk to this long side.
    """

    enabled: bool = True
    mp_min_confidence: float = 0.3
    haar: bool = True
    haar_max_side: int = 640
    haar_min_neighbors: int = 5
    haar_scale: float = 1.2
    haar_min_face: float = 0.08
    grow: float = 0.5
    blocks: int = 4
    verify: bool = True
    recheck_max_side: int = 800


_lock = threading.Lock()  # MediaPipe graphs and cascades are not thread safe
_models: dict[str, Any] = {}


def _model(name: str) -> Any:
    """The process-wide detector ``name`` (created on first use, under ``_lock``)."""
    if name not in _models:
        if name == "mediapipe":
            import mediapipe as mp

            # model_selection=1: the full-range model (faces up to ~5 m), shipped in the wheel
            _models[name] = mp.solutions.face_detection.FaceDetection(
                model_selection=1, min_detection_confidence=0.1
            )
        else:
            folder = cv2.data.haarcascades  # type: ignore[attr-defined]  # not in the stubs
            xml = os.path.join(folder, f"haarcascade_{name}.xml")
            cascade = cv2.CascadeClassifier(xml)
            if cascade.empty():
                raise RuntimeError(f"OpenCV cascade {xml} could not be loaded")
            _models[name] = cascade
    return _models[name]


def detect_mediapipe(rgb: np.ndarray, min_confidence: float = 0.3) -> list[Box]:
    """MediaPipe full-range face boxes in ``rgb`` (H, W, 3) uint8, score >= ``min_confidence``."""
    h, w = rgb.shape[:2]
    with _lock:
        result = _model("mediapipe").process(np.ascontiguousarray(rgb))
    boxes: list[Box] = []
    for det in result.detections or []:
        if det.score[0] < min_confidence:
            continue
        bb = det.location_data.relative_bounding_box
        boxes.append((bb.xmin * w, bb.ymin * h, (bb.xmin + bb.width) * w,
                      (bb.ymin + bb.height) * h))  # fmt: skip
    return boxes


def detect_haar(
    rgb: np.ndarray,
    max_side: int = 640,
    min_neighbors: int = 5,
    min_face: float = 0.08,
    scale: float = 1.2,
    cascades: Sequence[str] = ("frontalface_alt2", "profileface"),
    equalize: bool = True,
) -> list[Box]:
    """Haar face boxes in ``rgb`` (H, W, 3) uint8: by default the frontal (alt2) cascade and the
    profile one (both directions).

    The cascades run on a grey copy (histogram-equalised unless ``equalize`` is False) shrunk
    to ``max_side``; boxes are in ``rgb``'s pixels.
    """
    h, w = rgb.shape[:2]
    s = min(1.0, max_side / max(h, w))
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    if s < 1.0:
        grey = cv2.resize(grey, (round(w * s), round(h * s)), interpolation=cv2.INTER_AREA)
    grey = cv2.equalizeHist(grey) if equalize else grey
    side = max(20, round(min(grey.shape) * min_face))
    gw = grey.shape[1]
    found: list[tuple[np.ndarray, bool]] = []
    with _lock:
        for name in cascades:
            cascade = _model(name)
            found.append((cascade.detectMultiScale(grey, scale, min_neighbors,
                                                   minSize=(side, side)), False))  # fmt: skip
            if name == "profileface":  # the cascade sees one side only: run it mirrored too
                mirrored = np.ascontiguousarray(grey[:, ::-1])
                found.append((cascade.detectMultiScale(mirrored, scale, min_neighbors,
                                                       minSize=(side, side)), True))  # fmt: skip
    boxes: list[Box] = []
    for rects, flipped in found:
        for x, y, bw, bh in np.asarray(rects).reshape(-1, 4):
            x0 = gw - (x + bw) if flipped else x
            boxes.append((x0 / s, y / s, (x0 + bw) / s, (y + bh) / s))
    return boxes


def detect_faces(rgb: np.ndarray, params: FaceBlurParams | None = None) -> list[Box]:
    """Every face box the detectors find in ``rgb`` (H, W, 3) uint8 (tight, not enlarged)."""
    params = params or FaceBlurParams()
    boxes = detect_mediapipe(rgb, params.mp_min_confidence)
    if params.haar:
        boxes += detect_haar(rgb, params.haar_max_side, params.haar_min_neighbors,
                             params.haar_min_face, params.haar_scale)  # fmt: skip
    return boxes


def head_box(body_image: np.ndarray, scale: float = 1.0) -> Box | None:
    """A generous head box from one person's body keypoints, or None without both shoulders.

    Args:
        body_image: (8, 2) pixels in ``pose.base.BODY_JOINTS`` order (shoulders first), NaN
            where untracked.
        scale: multiplies the keypoints (e.g. preview size / recording size).

    Returns:
        A square ``1.2 * s`` wide, centred ``0.5 * s`` above the shoulder midpoint, where ``s``
        is the shoulder width, or 0.6 × the shoulder-to-hip length when that is more (a person
        turned sideways shows narrow shoulders; facing the camera, 0.6 × the torso is less than
        the shoulder width). The head of someone seated upright or leaning over the table lies
        inside: it is about 0.4 s wide, its top about 0.9 s above the shoulder line. The box
        ends 0.1 s below the shoulder line, above a hand at table height.
    """
    pts = np.asarray(body_image, dtype=float) * scale
    ls, rs = pts[0], pts[1]
    if not (np.isfinite(ls).all() and np.isfinite(rs).all()):
        return None
    mid = (ls + rs) / 2
    size = float(np.linalg.norm(ls - rs))
    hips = pts[6:8]
    if np.isfinite(hips).all():
        size = max(size, 0.6 * float(np.linalg.norm(hips.mean(axis=0) - mid)))
    if size < 2:
        return None
    # "up" is from the hips to the shoulders when the hips are seen, else image up
    up = np.array([0.0, -1.0])
    if np.isfinite(hips).all():
        d = mid - hips.mean(axis=0)
        if np.linalg.norm(d) > 1:
            up = d / np.linalg.norm(d)
    c = mid + up * 0.5 * size
    half = 0.6 * size
    return (c[0] - half, c[1] - half, c[0] + half, c[1] + half)


def scale_box(box: Sequence[float], s: float) -> Box:
    """``box`` with every coordinate multiplied by ``s`` (e.g. to a downscaled copy)."""
    x0, y0, x1, y1 = (float(v) * s for v in box)
    return (x0, y0, x1, y1)


def grow_box(box: Box, grow: float) -> Box:
    """``box`` enlarged by ``grow`` × its width/height on every side."""
    x0, y0, x1, y1 = box
    dx, dy = (x1 - x0) * grow, (y1 - y0) * grow
    return (x0 - dx, y0 - dy, x1 + dx, y1 + dy)


def _pixels(box: Box, shape: tuple[int, ...]) -> tuple[int, int, int, int]:
    """``box`` as whole pixel bounds (x0, y0, x1, y1) clipped to an image of ``shape``."""
    h, w = shape[:2]
    x0, y0, x1, y1 = box
    return (max(0, int(np.floor(x0))), max(0, int(np.floor(y0))), min(w, int(np.ceil(x1))),
            min(h, int(np.ceil(y1))))  # fmt: skip


def blur_boxes(rgb: np.ndarray, boxes: Iterable[Box], blocks: int = 4) -> np.ndarray:
    """A copy of ``rgb`` (H, W, 3) uint8 with each box (clipped to the image) pixelated to
    about ``blocks`` blocks across its short side and smoothed: no facial detail survives."""
    out = rgb.copy()
    for box in boxes:
        a, b, c, d = _pixels(box, out.shape)
        if c - a < 2 or d - b < 2:
            continue
        patch = out[b:d, a:c]
        short = min(c - a, d - b)
        sw = max(1, round(blocks * (c - a) / short))
        sh = max(1, round(blocks * (d - b) / short))
        small = cv2.resize(patch, (sw, sh), interpolation=cv2.INTER_AREA)
        out[b:d, a:c] = cv2.resize(small, (c - a, d - b), interpolation=cv2.INTER_LINEAR)
    return out


def blur_faces(
    rgb: np.ndarray, extra_regions: Sequence[Box] = (), params: FaceBlurParams | None = None
) -> tuple[np.ndarray, list[Box]]:
    """Find the faces in ``rgb`` and blur them, with ``extra_regions`` (e.g. ``head_box`` of
    each person's keypoints, in ``rgb``'s pixels) blurred as given.

    Args:
        rgb: (H, W, 3) uint8.
        extra_regions: boxes to blur whatever the detectors say (not enlarged further).
        params: detector and blur settings; ``params.enabled`` False returns ``rgb`` as is.

    Returns:
        (the blurred copy (H, W, 3) uint8, the regions blurred: detected faces enlarged by
        ``params.grow``, then ``extra_regions``).
    """
    params = params or FaceBlurParams()
    if not params.enabled:
        return rgb, []
    regions = [grow_box(b, params.grow) for b in detect_faces(rgb, params)]
    regions += [scale_box(b, 1.0) for b in extra_regions]
    out = blur_boxes(rgb, regions, params.blocks)
    if params.verify:
        out = recheck(out, out, regions, params)
    return out, regions


def recheck(
    img: np.ndarray, base: np.ndarray, regions: list[Box], params: FaceBlurParams
) -> np.ndarray:
    """The last check on a finished picture ``img`` (``base``: the same picture before anything
    was drawn on it), with the detectors at their most sensitive usual settings: MediaPipe
    (score >= 0.3) and OpenCV's default Haar frontal cascade at its default threshold.

    A blurred region holding a detection's centre is filled flat (its mean colour): a coarse
    light-dark pattern left by the blur, or lines drawn over it, can still look like a face to
    a cascade. A MediaPipe face outside every region (missed before) is blurred and appended
    to ``regions``. Returns ``base`` with those changes (itself when nothing was found).
    """
    mp_faces = detect_mediapipe(img, 0.3)
    haar = detect_haar(img, params.recheck_max_side, 3, params.haar_min_face, 1.1,
                       ("frontalface_default",), equalize=False)  # fmt: skip

    def holds(r: Box, b: Box) -> bool:  # the centre of detection b lies in region r
        return r[0] <= (b[0] + b[2]) / 2 <= r[2] and r[1] <= (b[1] + b[3]) / 2 <= r[3]

    flat = [r for r in regions if any(holds(r, b) for b in mp_faces + haar)]
    missed = [grow_box(b, params.grow) for b in mp_faces if not any(holds(r, b) for r in regions)]
    if not flat and not missed:
        return base
    out = blur_boxes(base, missed, params.blocks)
    regions += missed
    for x0, y0, x1, y1 in flat:
        a, b, c, d = _pixels((x0, y0, x1, y1), out.shape)
        if c > a and d > b:
            out[b:d, a:c] = out[b:d, a:c].reshape(-1, 3).mean(axis=0).astype(np.uint8)
    log.info("recheck: %d region(s) filled flat, %d face(s) added", len(flat), len(missed))
    return out


def faces_summary(params: FaceBlurParams | None, regions: dict[str, int]) -> dict[str, Any]:
    """summary.json's face keys: ``faces_blurred`` (bool) and ``faces.regions`` (image path in
    the analysis folder -> number of regions blurred in it)."""
    enabled = (params or FaceBlurParams()).enabled
    return {"faces_blurred": enabled, "faces": {"regions": regions if enabled else {}}}


def write_blurred(path: Path, rgb: np.ndarray) -> None:
    """Write ``rgb`` (H, W, 3) uint8 to ``path`` (format from the suffix) via a temporary file
    beside it, so a reader never sees half an image."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{threading.get_ident()}{path.suffix}")
    opts = [cv2.IMWRITE_JPEG_QUALITY, 90] if path.suffix.lower() in (".jpg", ".jpeg") else []
    if not cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), opts):
        raise OSError(f"could not write {tmp}")
    os.replace(tmp, path)


def ensure_blurred(path: Path, params: FaceBlurParams | None = None) -> int:
    """Blur the faces in a stored image written before faces were blurred, in place, once.

    A marker file beside it (``<name>.faces-blurred``) records that it is done, so serving the
    image again costs a ``stat``. Returns the number of regions blurred (0 when already done).
    """
    marker = path.with_name(path.name + MARKER_SUFFIX)
    if marker.exists():
        return 0
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:  # not a picture OpenCV can read (we only ever write PNG and JPEG)
        log.warning("stored image %s is not a readable picture; served as it is", path.name)
        return 0
    out, regions = blur_faces(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), params=params)
    if regions:
        write_blurred(path, out)
    marker.touch()
    log.info("blurred %d face region(s) in an image stored before blurring", len(regions))
    return len(regions)
