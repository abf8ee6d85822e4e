"""The frames calibration looks at: a few sampled from a recording, one chosen frame, or a photo.

Frames are (timeline index, (H, W, 3) uint8 RGB) pairs; the index is on the pipeline's
resampled timeline (``video.TIMELINE_FPS``), so that "frame 30" means the same frame to
calibration, the pose stage and the recording page.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from worker.pipeline import decode, video
from worker.pipeline.errors import CalibrationError, NotAVideoError
from worker.pipeline.video import TIMELINE_FPS

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".webp", ".tif", ".tiff"})

Frames = Sequence[tuple[int, np.ndarray]]  # (timeline index, (H, W, 3) uint8 RGB)
# keyframes alone do when there are distinct ones for this share of the sampled times
KEYFRAME_SHARE = 0.8


@dataclass(frozen=True)
class SamplingParams:
    """Which frames calibration looks at (it runs once per recording, on a few frames).

    Attributes:
        max_frames: at most this many frames, spread evenly over the recording.
        max_fps: never more than this many frames per second.
    """

    max_frames: int = 30
    max_fps: float = 5.0


def sample_indices(duration_s: float, sampling: SamplingParams) -> list[int]:
    """Timeline frame indices to calibrate on: evenly spread, at most ``max_frames``.

    Args:
        duration_s: the recording's length, seconds (inf or NaN: one frame).
        sampling: how many frames, at what rate at most.

    Returns:
        Sorted, distinct indices on the ``TIMELINE_FPS`` timeline.
    """
    total = max(1, math.floor(duration_s * TIMELINE_FPS)) if math.isfinite(duration_s) else 1
    n = max(1, min(sampling.max_frames, math.ceil(duration_s * sampling.max_fps), total))
    return sorted({min(total - 1, round((i + 0.5) * total / n)) for i in range(n)})


def read_frames(
    path: str | Path, info: video.MediaInfo, sampling: SamplingParams
) -> list[tuple[int, np.ndarray]]:
    """Decode the sampled frames of a recording.

    The keyframes nearest the sampled times when the stream has enough of them (only those are
    decoded: ``decode.keyframes_near``); otherwise decodes once, front to back, keeping only the
    sampled frames (through ``decode.iter_frames`` at the sampling rate).

    Args:
        path: the recording.
        info: its ``video.probe`` result.
        sampling: how many frames.

    Returns:
        At most ``sampling.max_frames`` (timeline index, (H, W, 3) uint8 RGB) pairs.
    """
    wanted = sample_indices(info.duration_s, sampling)
    keyframes = decode.keyframes_near(path, info, [k / TIMELINE_FPS for k in wanted])
    if len(keyframes) >= KEYFRAME_SHARE * len(wanted):  # phones: a keyframe every second or so
        return [(round(t * TIMELINE_FPS), rgb) for t, rgb in keyframes[: sampling.max_frames]]
    step = max(1, round(TIMELINE_FPS * (info.duration_s / max(len(wanted), 1))))
    rate = TIMELINE_FPS / step
    vparams = video.VideoParams(fps=rate, min_duration_s=0.0, max_duration_s=max(
        info.duration_s + 5.0, 1.0) if math.isfinite(info.duration_s) else 3600.0)  # fmt: skip
    out: list[tuple[int, np.ndarray]] = []
    for frame in decode.iter_frames(path, info, vparams):
        out.append((round(frame.time_s * TIMELINE_FPS), frame.rgb))
        if len(out) >= sampling.max_frames:
            break
    return out


def read_frame(path: str | Path, info: video.MediaInfo, index: int) -> list[tuple[int, np.ndarray]]:
    """The timeline frame ``index`` of a recording, as a one-frame list.

    Args:
        path: the recording.
        info: its ``video.probe`` result.
        index: frame on the ``TIMELINE_FPS`` timeline.

    Returns:
        [(index, (H, W, 3) uint8 RGB)].

    Raises:
        CalibrationError: the recording has no such frame.
    """
    vparams = video.VideoParams(min_duration_s=0.0, max_duration_s=1e9)
    frame = next(decode.iter_frames(path, info, vparams, index, index + 1), None)
    if frame is None:
        raise CalibrationError(f"The recording has no frame {index}.")
    return [(frame.index, frame.rgb)]


def read_image(path: str | Path) -> list[tuple[int, np.ndarray]]:
    """A still photo as a one-frame recording, [(0, (H, W, 3) uint8 RGB)].

    Raises:
        NotAVideoError: the file is not a readable image.
    """
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise NotAVideoError(f"The image {Path(path).name} could not be read.")
    return [(0, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))]


MEDIAN_FRAMES = 9  # frames the still image is the median of


def still_image(frames: list[np.ndarray], long_px: int, at_most: int = MEDIAN_FRAMES) -> np.ndarray:
    """The frames' pixel-wise median at ``long_px`` (the arm that moves over the box is gone
    where it did not stay; the box, which does not move, stays sharp).

    Args:
        frames: (H, W, 3) uint8 RGB frames of one static camera (e.g. the kept ones).
        long_px: the result's long side (never larger than the frames').
        at_most: so many frames, evenly spread, are used.

    Returns:
        (h, w, 3) uint8 RGB.
    """
    if not frames:
        raise ValueError("no frames")
    h, w = frames[0].shape[:2]
    s = min(1.0, long_px / max(h, w))
    size = (max(1, round(w * s)), max(1, round(h * s)))
    pick = np.unique(np.linspace(0, len(frames) - 1, min(at_most, len(frames))).round().astype(int))
    small = np.stack([cv2.resize(frames[i], size, interpolation=cv2.INTER_AREA) for i in pick])
    return np.sort(small, axis=0)[len(small) // 2]
