"""Stage 1, video: open a phone recording and check it (media facts, acceptance rules).

PyAV / FFmpeg, so H.264, HEVC and VP9 in mp4/mov/webm all work. A stream whose container states
no duration (a raw H.264 stream) has it measured from its packets, so the length limits still
hold. Decoding the frames, resampled to the 22 fps timeline, is ``worker.pipeline.decode``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, replace
from fractions import Fraction
from pathlib import Path

import av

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
    frame_count: int = 0  # as the container states it; 0 = not stated
    duration_measured: bool = False  # the container stated none: measured from the packets

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def open_container(path: Path) -> av.container.InputContainer:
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


def _duration_s(container: av.container.InputContainer, stream: av.video.VideoStream) -> float:
    if stream.duration is not None and stream.time_base is not None:
        return float(stream.duration * stream.time_base)
    if container.duration is not None:
        return container.duration / av.time_base
    return math.nan


def measure_duration(path: str | Path, fps: float, limit_s: float = math.inf) -> float:
    """The duration (s) of a stream whose container states none, read from its packets.

    The span of the packets' timestamps, or (a raw H.264 stream has none) their count /
    ``fps``. Reading stops once more than ``limit_s + 1`` s were seen, so a stream past the
    length limit costs no more than that; a read error ends the count where it happened.

    Args:
        path: the recording.
        fps: its frame rate (the stream's average or guessed rate), > 0.
        limit_s: the longest duration that matters (``VideoParams.max_duration_s``).
    """
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    cap = math.ceil((limit_s + 1.0) * fps) + 1 if math.isfinite(limit_s) else None
    count, first, last = 0, math.inf, -math.inf
    container = open_container(Path(path))
    try:
        stream = container.streams.video[0]
        packets = container.demux(stream)
        while cap is None or count <= cap:
            try:
                packet = next(packets, None)
            except av.error.FFmpegError:
                break
            if packet is None:
                break
            if packet.size == 0:
                continue
            count += 1
            if packet.pts is not None and packet.time_base is not None:
                t = float(packet.pts * packet.time_base)
                first, last = min(first, t), max(last, t)
    finally:
        container.close()
    if last > first:
        return last - first + 1.0 / fps
    return count / fps


def probe(path: str | Path, params: VideoParams | None = None) -> MediaInfo:
    """Read a recording's media facts and check them against ``params``.

    Decodes only the first frame (to learn the rotation and prove the stream decodes).

    Raises:
        NotAVideoError, UndecodableVideoError, NoFramesError, VideoTooShortError,
        VideoTooLongError, UnsupportedResolutionError: with a reason for the user.
    """
    params = params or VideoParams()
    path = Path(path)
    container = open_container(path)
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
        duration = _duration_s(container, stream)
        measured = not math.isfinite(duration) and float(rate) > 0
        info = MediaInfo(
            container=container.format.name,
            codec=stream.codec_context.name,
            width=w,
            height=h,
            fps=float(rate),
            duration_s=duration,
            rotation_deg=rotation,
            size_bytes=path.stat().st_size,
            frame_count=int(stream.frames or 0),
            duration_measured=measured,
        )
    finally:
        container.close()
    if measured:
        # no stated duration (raw H.264): measure it, so the length limits hold
        info = replace(info, duration_s=measure_duration(path, info.fps, params.max_duration_s))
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
