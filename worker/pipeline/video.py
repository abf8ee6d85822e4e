"""Stage 1, video: open a phone recording, check it, and stream RGB frames resampled to 22 fps.

Frames are decoded one at a time (PyAV / FFmpeg, so H.264, HEVC and VP9 in mp4/mov/webm all
work) and never held as a whole video. Resampling is by presentation timestamp, so variable
frame-rate phone video gives evenly spaced output frames: output frame k is the source frame
whose timestamp is nearest to ``t0 + k / fps`` (t0 = first frame's timestamp).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from worker.pipeline.errors import (
    NoFramesError,
    NotAVideoError,
    UndecodableVideoError,
    UnsupportedResolutionError,
    VideoTooLongError,
    VideoTooShortError,
)

log = logging.getLogger(__name__)

# FFmpeg's log chatter about damaged streams goes to our logger, not the terminal.
av.logging.set_level(av.logging.ERROR)


# The pipeline's timeline: every frame index (pose, calibration, clicked corners) counts frames
# resampled to this rate (the paper standardises to 22 fps).
TIMELINE_FPS = 22.0


@dataclass(frozen=True)
class VideoParams:
    """Acceptance rules and resampling for recordings.

    Attributes:
        fps: output frame rate (``TIMELINE_FPS``).
        min_duration_s: shorter recordings are rejected (a BBT takes 60 s per hand).
        max_duration_s: longer recordings are rejected (configurable; default 5 min).
        min_side_px: smallest accepted short side after rotation.
        max_side_px: largest accepted long side (8K and up is refused).
    """

    fps: float = TIMELINE_FPS
    min_duration_s: float = 3.0
    max_duration_s: float = 300.0
    min_side_px: int = 160
    max_side_px: int = 4096


@dataclass(frozen=True)
class MediaInfo:
    """Facts about a recording, as displayed (width/height after the rotation flag)."""

    container: str
    codec: str
    width: int
    height: int
    fps: float
    duration_s: float
    rotation_deg: int
    size_bytes: int

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


@dataclass(frozen=True)
class Frame:
    """One resampled frame.

    Attributes:
        index: output frame number k (0-based, global across chunks).
        time_s: k / fps, seconds from the first frame.
        source_time_s: timestamp of the source frame that was picked, seconds from the first.
        rgb: (H, W, 3) uint8, already rotated upright.
        scale: rgb size / recording size (1.0 unless ``max_side`` shrank it).
    """

    index: int
    time_s: float
    source_time_s: float
    rgb: np.ndarray
    scale: float = 1.0


def _open(path: Path) -> av.container.InputContainer:
    if not path.is_file():
        raise NotAVideoError(f"The file {path.name} does not exist.")
    if path.stat().st_size == 0:
        raise NotAVideoError("The file is empty. Upload the recording again.")
    try:
        container = av.open(str(path), mode="r")
    except (av.error.FFmpegError, UnicodeDecodeError) as exc:
        raise NotAVideoError(
            "This file is not a video we can read (it may be damaged, truncated or another kind "
            "of file). Export the recording again as MP4 or MOV and upload that."
        ) from exc
    if not container.streams.video:
        container.close()
        raise NotAVideoError("This file has no video track. Upload the camera recording itself.")
    if container.format.name == "image2" or container.format.name.endswith("_pipe"):
        container.close()
        raise NotAVideoError("This is a still image, not a video. Upload the recording itself.")
    return container


def _rotate(rgb: np.ndarray, rotation_deg: int) -> np.ndarray:
    # PyAV reports the display rotation counter-clockwise; undo it so the person stands upright.
    quarter_turns = (rotation_deg // 90) % 4
    return np.ascontiguousarray(np.rot90(rgb, k=quarter_turns)) if quarter_turns else rgb


def _duration_s(container: av.container.InputContainer, stream: av.video.VideoStream) -> float:
    if stream.duration is not None and stream.time_base is not None:
        return float(stream.duration * stream.time_base)
    if container.duration is not None:
        return container.duration / av.time_base
    return math.nan


def probe(path: str | Path, params: VideoParams | None = None) -> MediaInfo:
    """Read a recording's media facts and check them against ``params``.

    Decodes only the first frame (to learn the rotation and prove the stream decodes).

    Raises:
        NotAVideoError, UndecodableVideoError, NoFramesError, VideoTooShortError,
        VideoTooLongError, UnsupportedResolutionError: with a reason for the user.
    """
    params = params or VideoParams()
    path = Path(path)
    container = _open(path)
    try:
        stream = container.streams.video[0]
        try:
            first = next(container.decode(stream), None)
        except av.error.FFmpegError as exc:
            raise UndecodableVideoError(
                "The video track could not be decoded. The file may be damaged; "
                "export the recording again and upload that."
            ) from exc
        if first is None:
            raise NoFramesError("The video contains no frames. Upload the full recording.")
        rotation = round(first.rotation or 0) % 360
        w, h = first.width, first.height
        if rotation in (90, 270):
            w, h = h, w
        rate = stream.average_rate or stream.guessed_rate or Fraction(0)
        info = MediaInfo(
            container=container.format.name,
            codec=stream.codec_context.name,
            width=w,
            height=h,
            fps=float(rate),
            duration_s=_duration_s(container, stream),
            rotation_deg=rotation,
            size_bytes=path.stat().st_size,
        )
    finally:
        container.close()
    check(info, params)
    return info


def check(info: MediaInfo, params: VideoParams) -> None:
    """Refuse recordings outside the accepted duration and resolution."""
    short, long_ = min(info.width, info.height), max(info.width, info.height)
    if short < params.min_side_px or long_ > params.max_side_px:
        raise UnsupportedResolutionError(
            f"The video is {info.width}×{info.height} pixels; recordings must be between "
            f"{params.min_side_px} px (short side) and {params.max_side_px} px (long side). "
            "Record at 720p or 1080p."
        )
    if math.isfinite(info.duration_s):
        check_duration(info.duration_s, params)


def check_duration(duration_s: float, params: VideoParams) -> None:
    if duration_s < params.min_duration_s:
        raise VideoTooShortError(
            f"The video is only {duration_s:.1f} s long; at least {params.min_duration_s:.0f} s "
            "are needed. Upload the whole test (one minute per hand)."
        )
    if duration_s > params.max_duration_s:
        raise VideoTooLongError(
            f"The video is {duration_s / 60:.1f} min long; the limit is "
            f"{params.max_duration_s / 60:.1f} min. Trim it to the test itself and upload again."
        )


def expected_frame_count(info: MediaInfo, params: VideoParams) -> int:
    """Number of resampled frames the recording should give (from its stated duration)."""
    if not math.isfinite(info.duration_s):
        return 0
    return math.floor(info.duration_s * params.fps + 1e-6)


def iter_frames(
    path: str | Path,
    info: MediaInfo,
    params: VideoParams | None = None,
    start_index: int = 0,
    stop_index: int | None = None,
    t0: float | None = None,
    max_side: int | None = None,
) -> Iterator[Frame]:
    """Stream resampled RGB frames ``start_index <= k < stop_index``.

    Seeks to the keyframe before ``start_index``, so one frame or a range (calibration's
    sampled frames) is read without decoding from the start. Memory is two decoded frames,
    whatever the video's length.

    Args:
        path: the recording.
        info: its ``probe`` result (gives the rotation).
        params: resampling rate and duration limit.
        start_index, stop_index: output frame range; ``None`` = to the end.
        t0: timestamp (s) of the stream's first frame; found by decoding when ``None``.
        max_side: shrink frames whose long side exceeds this (done by FFmpeg's scaler while
            converting to RGB, cheaper than converting at full size and resizing).

    Yields:
        Frame with ``rgb`` (H, W, 3) uint8, upright.

    Raises:
        UndecodableVideoError: the stream breaks before any frame of the range was decoded.
        NoFramesError: nothing decodes at all.
        VideoTooLongError: decoding runs past the duration limit (the container lied).
    """
    params = params or VideoParams()
    step = 1.0 / params.fps
    scale = min(1.0, max_side / max(info.width, info.height)) if max_side else 1.0

    def emit(k: int, t: float, frame: av.VideoFrame) -> Frame:
        return Frame(k, k * step, t, _to_rgb(frame, info.rotation_deg, scale), scale)

    container = _open(Path(path))
    try:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        if t0 is None:
            t0 = first_timestamp(container, stream)
        start_time = t0 + start_index * step
        if start_index > 0:
            # Seek lands on the keyframe at or before this timestamp.
            assert stream.time_base is not None
            container.seek(int(max(start_time - 1.0, 0) / stream.time_base), stream=stream)
        k = start_index
        prev: tuple[float, av.VideoFrame] | None = None
        produced = 0
        frames = container.decode(stream)
        while stop_index is None or k < stop_index:
            try:
                frame = next(frames, None)
            except av.error.FFmpegError as exc:
                if produced == 0 and prev is None:
                    raise UndecodableVideoError(
                        "The video track could not be decoded. The file may be damaged; "
                        "export the recording again and upload that."
                    ) from exc
                log.warning("decoding stopped early at output frame %d: %s", k, exc)
                break
            if frame is None:
                break
            t = float(frame.time if frame.time is not None else 0.0) - t0
            if t > params.max_duration_s + 1.0:
                check_duration(t, params)
            while (stop_index is None or k < stop_index) and k * step <= t:
                pick_t, pick = (
                    prev
                    if prev is not None and (k * step - prev[0]) < (t - k * step)
                    else (t, frame)
                )
                if pick_t >= -0.5 * step:
                    yield emit(k, pick_t, pick)
                    produced += 1
                k += 1
            prev = (t, frame)
        # Targets after the last frame but within half a source frame interval still get it.
        if prev is not None and (stop_index is None or k < stop_index):
            src_step = 1.0 / info.fps if info.fps > 0 else step
            if k * step <= prev[0] + 0.5 * src_step:
                yield emit(k, prev[0], prev[1])
                produced += 1
        if produced == 0 and start_index == 0:
            raise NoFramesError("The video contains no frames that could be decoded.")
    finally:
        container.close()


def first_timestamp(container: av.container.InputContainer, stream: av.video.VideoStream) -> float:
    """Timestamp (s) of the first decodable frame; rewinds the container afterwards."""
    try:
        first = next(container.decode(stream), None)
    except av.error.FFmpegError as exc:
        raise UndecodableVideoError(
            "The video track could not be decoded. The file may be damaged; "
            "export the recording again and upload that."
        ) from exc
    if first is None:
        raise NoFramesError("The video contains no frames. Upload the full recording.")
    t0 = float(first.time or 0.0)
    container.seek(0, stream=stream)
    return t0


def _to_rgb(frame: av.VideoFrame, rotation_deg: int, scale: float = 1.0) -> np.ndarray:
    if scale < 1.0:
        w, h = round(frame.width * scale), round(frame.height * scale)
        rgb = frame.to_ndarray(width=w, height=h, format="rgb24", interpolation="AREA")
    else:
        rgb = frame.to_ndarray(format="rgb24")
    # Rows can be padded (odd widths); models want one contiguous block.
    return np.ascontiguousarray(_rotate(rgb, rotation_deg))
