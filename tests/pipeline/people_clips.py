"""Test clips made from real footage with known answers: a second real person beside the
patient, and occluders pasted over a real hand (issue 10).

Everything here is built from ../shared/media frames; callers skip when that folder is absent.
People are cut out with MediaPipe's selfie segmentation (in the wheel) and pasted onto a grey
canvas, so where each person stands is known exactly: a keypoint of the source clip maps to
``offset + scale * point`` (mirrored first when ``mirror``) in the composite.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

from worker.pipeline import decode, video
from worker.pipeline.pose.base import BODY_INDEX, PoseSequence

BACKGROUND = 70


def read_frames(path: Path, fps: float, seconds: float, start_s: float = 0.0) -> list[np.ndarray]:
    """RGB frames (H, W, 3) uint8 of ``path`` resampled to ``fps`` from ``start_s`` (the test
    is skipped when the media file is not there)."""
    if not path.is_file():
        import pytest

        pytest.skip(f"{path.name} not found in the media folder")
    params = video.VideoParams(fps=fps, min_duration_s=0.5)
    info = video.probe(path, params)
    first, last = round(start_s * fps), round((start_s + seconds) * fps)
    frames = decode.iter_frames(path, info, params, start_index=first, stop_index=last)
    return [f.rgb for f in frames]


def person_masks(frames: list[np.ndarray]) -> list[np.ndarray]:
    """(H, W) float masks in [0, 1] of the person in each frame (selfie segmentation)."""
    import mediapipe as mp

    out = []
    with mp.solutions.selfie_segmentation.SelfieSegmentation(model_selection=1) as seg:
        for rgb in frames:
            m = seg.process(rgb).segmentation_mask
            out.append(np.clip((m - 0.3) / 0.4, 0.0, 1.0).astype(np.float32))
    return out


@dataclass(frozen=True)
class Placement:
    """Where a source clip's person is pasted: ``canvas = offset + scale * p`` for a source
    point p (after mirroring p.x -> src_width - p.x when ``mirror``)."""

    scale: float
    offset: tuple[float, float]
    mirror: bool
    src_width: int

    def unmap(self, pts: np.ndarray) -> np.ndarray:
        """(..., 2) canvas px -> (..., 2) source px (the inverse of ``map``)."""
        p = (np.array(pts, dtype=float) - np.asarray(self.offset)) / self.scale
        if self.mirror:
            p[..., 0] = self.src_width - p[..., 0]
        return p

    def map(self, pts: np.ndarray) -> np.ndarray:
        """(..., 2) source px -> (..., 2) canvas px."""
        p = np.array(pts, dtype=float)
        if self.mirror:
            p[..., 0] = self.src_width - p[..., 0]
        return np.asarray(self.offset) + self.scale * p


def paste(canvas: np.ndarray, rgb: np.ndarray, mask: np.ndarray, where: Placement) -> None:
    """Blend ``rgb`` (masked) onto ``canvas`` in place at ``where``."""
    if where.mirror:
        rgb, mask = rgb[:, ::-1], mask[:, ::-1]
    h, w = rgb.shape[:2]
    size = (round(w * where.scale), round(h * where.scale))
    small = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA).astype(np.float32)
    m = cv2.resize(mask, size, interpolation=cv2.INTER_AREA)[..., None]
    x0, y0 = round(where.offset[0]), round(where.offset[1])
    H, W = canvas.shape[:2]
    cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x0 + size[0], W), min(y0 + size[1], H)
    if cx1 <= cx0 or cy1 <= cy0:
        return
    sub = canvas[cy0:cy1, cx0:cx1].astype(np.float32)
    src = small[cy0 - y0 : cy1 - y0, cx0 - x0 : cx1 - x0]
    mm = m[cy0 - y0 : cy1 - y0, cx0 - x0 : cx1 - x0]
    canvas[cy0:cy1, cx0:cx1] = (mm * src + (1 - mm) * sub).round().astype(np.uint8)


def composite(
    patient: list[np.ndarray],
    other: list[np.ndarray] | None,
    size: tuple[int, int],
    at_patient: Placement,
    at_other: Placement | None = None,
    other_in_front: bool = True,
) -> list[np.ndarray]:
    """Frames with both people pasted (the other person drawn over the patient when
    ``other_in_front``, as a therapist's hand over the patient's); the patient alone when
    ``other`` is None."""
    pm = person_masks(patient)
    om = person_masks(other) if other else []
    out = []
    for i in range(len(patient)):
        canvas = np.full((size[1], size[0], 3), BACKGROUND, np.uint8)
        layers = [(patient[i], pm[i], at_patient)]
        if other and at_other:
            j = i % len(other)
            layers.append((other[j], om[j], at_other))
        for rgb, mask, where in layers if other_in_front else layers[::-1]:
            paste(canvas, rgb, mask, where)
        out.append(canvas)
    return out


def write(path: Path, frames: list[np.ndarray], fps: float) -> Path:
    """Encode ``frames`` (RGB) as lossless H.264 at ``fps``, the same bytes on every run.

    ``tests.clips.make_clip`` (lossy x264) is not repeatable here: the same frames encoded in
    two processes decoded up to 53 grey levels apart, depending on what ran before (after
    MediaPipe had run, or on the first RGB -> YUV conversion in a process), and every number
    of the occlusion bench moved with it (the held-out bar's valid fraction 0.30-0.68, since
    the occluders follow the clean clip's hand). Lossless (qp 0), one thread, and the colour
    conversion done here make the clips, and so the known answers, repeatable; what remains
    is YUV 4:2:0 rounding (mean 0.8 grey levels)."""
    import av

    h, w = frames[0].shape[:2]
    tb = Fraction(1, 1000)
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=round(fps))
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        stream.time_base = stream.codec_context.time_base = tb
        stream.options = {"threads": "1", "qp": "0"}
        for i, rgb in enumerate(frames):
            # RGB -> YUV 4:2:0 here, not in libswscale (whose first call in a process rounds
            # differently from later ones).
            yuv = np.asarray(
                cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2YUV_I420), np.uint8
            )
            frame = av.VideoFrame.from_ndarray(yuv, format="yuv420p")
            frame.pts, frame.time_base = round(i / fps / tb), tb
            for packet in stream.encode(frame):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    return path


def band(
    frames: list[np.ndarray],
    centres: np.ndarray,
    along: np.ndarray,
    length: float,
    width: float,
    colour: tuple[int, int, int] = (25, 25, 30),
) -> list[np.ndarray]:
    """Paste a filled rectangle on each frame: centred at ``centres[i]`` (N, 2) px, its long
    side ``length`` px across the direction ``along[i]`` (N, 2), ``width`` px along it (a brace
    over the wrist, a bar across the fingers). Frames whose centre is NaN are left as they are."""
    out = []
    for rgb, quad in zip(frames, band_quads(centres, along, length, width), strict=True):
        img = rgb.copy()
        if np.isfinite(quad).all():
            cv2.fillConvexPoly(img, np.round(quad).astype(np.int32), colour, cv2.LINE_AA)
        out.append(img)
    return out


def band_quads(centres: np.ndarray, along: np.ndarray, length: float, width: float) -> np.ndarray:
    """(N, 4, 2) px corners of the rectangles ``band`` pastes (NaN where none is pasted)."""
    quads = np.full((len(centres), 4, 2), np.nan)
    for i, (c, d) in enumerate(zip(centres, along, strict=True)):
        if np.isfinite(c).all() and np.isfinite(d).all() and np.linalg.norm(d) > 1e-6:
            u = d / np.linalg.norm(d)  # along the forearm
            n = np.array([-u[1], u[0]])  # across it
            hl, hw = 0.5 * length * n, 0.5 * width * u
            quads[i] = [c - hl - hw, c + hl - hw, c + hl + hw, c - hl + hw]
    return quads


# Each finger's four keypoints (thumb CMC..tip, index MCP..tip, ...), MediaPipe order.
FINGERS = tuple(tuple(range(1 + 4 * f, 5 + 4 * f)) for f in range(5))


def under(quads: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, K) bool: point k of frame i (``points`` (N, K, 2) px) lies inside ``quads[i]``
    (N, 4, 2) px; False where either is NaN."""
    out = np.zeros(points.shape[:2], dtype=bool)
    for i, (q, pts) in enumerate(zip(quads, points, strict=True)):
        if not np.isfinite(q).all():
            continue
        # Inside a convex quad: on the same side of all four edges.
        edges = np.roll(q, -1, axis=0) - q
        rel = pts[:, None, :] - q[None]
        cross = edges[None, :, 0] * rel[..., 1] - edges[None, :, 1] * rel[..., 0]
        out[i] = ((cross >= 0).all(axis=1) | (cross <= 0).all(axis=1)) & np.isfinite(pts).all(1)
    return out


def fingers_seen(covered: np.ndarray, most: int = 2) -> np.ndarray:
    """(N,) bool: a person can see the fingers: no finger has more than ``most`` of its four
    keypoints under the occluder (``covered`` (N, 21) from ``under`` on the clean hand)."""
    return np.all([covered[:, list(f)].sum(axis=1) <= most for f in FINGERS], axis=0)


def nearest_filled(a: np.ndarray) -> np.ndarray:
    """(T, ...) with every NaN frame replaced by the nearest finite frame."""
    ok = np.isfinite(a.reshape(len(a), -1)).all(axis=1)
    idx = np.flatnonzero(ok)
    return np.array([a[i] if ok[i] else a[idx[np.argmin(abs(idx - i))]] for i in range(len(a))])


# (centres (N, 2) px, direction (N, 2), length px, width px, RGB colour): a ``band`` rectangle
Occluder = tuple[np.ndarray, np.ndarray, float, float, tuple[int, int, int]]


def occluders(pose: PoseSequence) -> dict[str, Occluder]:
    """Where to paste each occluder on a clip, from the clean clip's ``pose`` (its tested
    hand): "brace", a dark band over the forearm just above the wrist; "bar", a box wall across
    the fingers; "block", a red block in the grasp. Frames without keypoints use the nearest
    ones."""
    body, hand = pose.body_image, nearest_filled(pose.hand_image)
    wrist = nearest_filled(body[:, BODY_INDEX[f"{pose.hand}_wrist"]])
    fore = wrist - nearest_filled(body[:, BODY_INDEX[f"{pose.hand}_elbow"]])
    shoulders = float(np.nanmedian(np.linalg.norm(body[:, 0] - body[:, 1], axis=1)))
    palm = hand[:, 9] - hand[:, 0]
    size = float(np.median(np.linalg.norm(palm, axis=1)))
    tips = hand[:, [8, 12, 16, 20]].mean(axis=1)
    return {
        "brace": (wrist - 0.15 * fore, fore, 0.35 * shoulders,
                  0.3 * float(np.linalg.norm(fore, axis=1).mean()), (25, 25, 30)),
        "bar": (0.5 * (hand[:, 9] + tips), palm, 2.0 * size, 0.35 * size, (150, 120, 90)),
        "block": (hand[:, [2, 5]].mean(axis=1), palm, 0.7 * size, 0.7 * size, (200, 40, 40)),
    }  # fmt: skip
