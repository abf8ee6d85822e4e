"""Stage 1, decoding: stream a probed recording's RGB frames, resampled to the 22 fps timeline.

Frames are decoded one at a time and never held as a whole video. Resampling is by
presentation timestamp, so variable frame-rate phone video gives evenly spaced output frames:
output frame k is the source frame whose timestamp is nearest to ``t0 + k / fps`` (t0 = first
frame's timestamp).

A damaged file is decoded as far as it goes, never silently: ``iter_frames`` fills a
``DecodeReport`` (packets that would not decode, where the frames ended) and
``integrity_warnings`` turns it into the sentences a therapist sees ("the file ends early at
2.9 s of 7.7 s").
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import av
import numpy as np

from worker.pipeline.errors import NoFramesError, UndecodableVideoError
from worker.pipeline.video import (
    TIMELINE_FPS,
    MediaInfo,
    VideoParams,
    check_duration,
    open_container,
)

log = logging.getLogger(__name__)


@dataclass
class DecodeReport:
    """What decoding a recording found, filled in by ``iter_frames`` as it goes.

    Attributes:
        frames: source frames decoded.
        last_time_s: timestamp of the last decoded frame, s from the first (None: none yet).
        damaged: ``[start_s, end_s]`` ranges (s from the first frame) whose packets failed to
            decode or whose frames are missing, merged and in time order.
        read_error: why reading the file stopped before its end ("" if it did not).
        complete: decoding ran from the first frame to the end of the stream.
    """

    frames: int = 0
    last_time_s: float | None = None
    damaged: list[list[float]] = field(default_factory=list)
    read_error: str = ""
    complete: bool = False

    def mark_damaged(self, start_s: float, end_s: float, merge_within_s: float) -> None:
        start_s, end_s = max(start_s, 0.0), max(end_s, start_s, 0.0)
        if self.damaged and start_s <= self.damaged[-1][1] + merge_within_s:
            self.damaged[-1][1] = max(self.damaged[-1][1], end_s)
        else:
            self.damaged.append([start_s, end_s])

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


def _rotate(rgb: np.ndarray, rotation_deg: int) -> np.ndarray:
    # PyAV reports the display rotation counter-clockwise; undo it so the person stands upright.
    quarter_turns = (rotation_deg // 90) % 4
    return np.ascontiguousarray(np.rot90(rgb, k=quarter_turns)) if quarter_turns else rgb


def iter_frames(
    path: str | Path,
    info: MediaInfo,
    params: VideoParams | None = None,
    start_index: int = 0,
    stop_index: int | None = None,
    t0: float | None = None,
    max_side: int | None = None,
    report: DecodeReport | None = None,
) -> Iterator[Frame]:
    """Stream resampled RGB frames ``start_index <= k < stop_index``.

    Seeks to the keyframe before ``start_index``, so one frame or a range (calibration's
    sampled frames) is read without decoding from the start (a stream that cannot seek, such
    as raw H.264, is decoded from its start instead). Memory is two decoded frames, whatever
    the video's length. A packet that fails to decode is skipped and recorded in ``report``,
    so a damaged middle costs only its own frames; a read error ends the stream there.

    Args:
        path: the recording.
        info: its ``probe`` result (gives the rotation).
        params: resampling rate and duration limit.
        start_index, stop_index: output frame range; ``None`` = to the end.
        t0: timestamp (s) of the stream's first frame; found by decoding when ``None``.
        max_side: shrink frames whose long side exceeds this (done by FFmpeg's scaler while
            converting to RGB, cheaper than converting at full size and resizing).
        report: filled in as frames are decoded (see ``DecodeReport``; read it once the
            iteration is over); ``integrity_warnings`` words it for the user.

    Yields:
        Frame with ``rgb`` (H, W, 3) uint8, upright.

    Raises:
        UndecodableVideoError: nothing of the range decodes because the stream is damaged.
        NoFramesError: nothing decodes at all.
        VideoTooLongError: decoding runs past the duration limit (the container lied).
    """
    params = params or VideoParams()
    path = Path(path)
    step = 1.0 / params.fps
    src_step = 1.0 / info.fps if info.fps > 0 else step
    scale = min(1.0, max_side / max(info.width, info.height)) if max_side else 1.0
    report = report if report is not None else DecodeReport()
    # a jump between decoded frames longer than this is frames missing, not variable frame rate
    gap_s = max(0.5, 10 * src_step)

    def emit(k: int, t: float, frame: av.VideoFrame) -> Frame:
        return Frame(k, k * step, t, _to_rgb(frame, info.rotation_deg, scale), scale)

    if t0 is None and start_index > 0:
        t0 = first_timestamp(path)
    container = open_container(path)
    try:
        stream = _video_stream(container)
        if start_index > 0:
            assert t0 is not None
            target = max(t0 + start_index * step - 1.0, 0.0)
            if not _seek(container, stream, target):
                container.close()
                container = open_container(path)
                stream = _video_stream(container)
        k = start_index
        prev: tuple[float, av.VideoFrame] | None = None
        produced = 0
        for t_abs, frame in _decode(container, stream, src_step, report):
            base = t0 if t0 is not None else (t_abs if frame is not None else 0.0)
            t = t_abs - base
            if frame is None:  # a packet that would not decode
                report.mark_damaged(t, t + src_step, gap_s)
                continue
            t0 = base
            if prev is not None and t - prev[0] > gap_s:
                report.mark_damaged(prev[0] + src_step, t, gap_s)
            report.frames += 1
            report.last_time_s = t if report.last_time_s is None else max(report.last_time_s, t)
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
            if stop_index is not None and k >= stop_index:
                break
        else:
            report.complete = start_index == 0 and not report.read_error
        # Targets after the last frame but within half a source frame interval still get it.
        wanted = stop_index is None or k < stop_index
        if prev is not None and wanted and k * step <= prev[0] + 0.5 * src_step:
            yield emit(k, prev[0], prev[1])
            produced += 1
        if produced == 0 and start_index == 0:
            if report.damaged or report.read_error:
                raise UndecodableVideoError(
                    "The video track could not be decoded. The file may be damaged; "
                    "export the recording again and upload that."
                )
            raise NoFramesError("The video contains no frames that could be decoded.")
    finally:
        container.close()


def keyframes_near(
    path: str | Path, info: MediaInfo, times_s: list[float]
) -> list[tuple[float, np.ndarray]]:
    """The keyframe nearest each of ``times_s`` (s from the first keyframe), distinct, in time
    order, as (time s, (H, W, 3) uint8 RGB upright). The keyframes are chosen from the packets'
    timestamps and only the chosen ones are decoded (a keyframe decodes on its own): a small
    share of the work of decoding every frame, or every keyframe. Calibration needs frames
    spread over the recording, not particular ones.

    Returns:
        [] when the stream's keyframes carry no timestamps (they could not be placed), or
        nothing decodes; the caller then decodes every frame.
    """
    container = open_container(Path(path))
    try:
        stream = _video_stream(container)
        if stream.time_base is None:
            return []
        keys: list[tuple[float, av.Packet]] = []
        for packet in container.demux(stream):
            if packet.is_keyframe and packet.size:
                if packet.pts is None:
                    return []
                keys.append((float(packet.pts * stream.time_base), packet))
        if not keys:
            return []
        keys.sort(key=lambda k: k[0])
        starts = np.array([t for t, _ in keys]) - keys[0][0]
        chosen = sorted({int(np.argmin(np.abs(starts - t))) for t in times_s})
        stream.codec_context.skip_frame = "NONKEY"
        out: list[tuple[float, np.ndarray]] = []
        for i in chosen:
            try:
                frames = stream.codec_context.decode(keys[i][1])
                frames += stream.codec_context.decode(None)  # drain: threads hold frames back
            except av.error.FFmpegError:
                continue
            if frames:
                out.append((float(starts[i]), _to_rgb(frames[-1], info.rotation_deg)))
            stream.codec_context.flush_buffers()
        return out
    except av.error.FFmpegError:
        return []
    finally:
        container.close()


def _video_stream(container: av.container.InputContainer) -> av.video.VideoStream:
    stream = container.streams.video[0]
    stream.thread_type = "AUTO"
    return stream


def _seek(container: av.container.InputContainer, stream: av.video.VideoStream, t: float) -> bool:
    """Seek to the keyframe at or before ``t`` (s); False when the stream cannot seek."""
    if stream.time_base is None:
        return False
    try:
        container.seek(int(t / stream.time_base), stream=stream)
    except av.error.FFmpegError:
        return False
    return True


def _decode(
    container: av.container.InputContainer,
    stream: av.video.VideoStream,
    src_step: float,
    report: DecodeReport,
) -> Iterator[tuple[float, av.VideoFrame | None]]:
    """``(timestamp s, frame)`` packet by packet, in presentation order; ``(timestamp, None)``
    for a packet that failed to decode. Frames without timestamps (raw H.264) are timed by
    their count; a read error ends the stream (``report.read_error``)."""
    count = 0
    last = 0.0
    packets = container.demux(stream)
    while True:
        try:
            packet = next(packets, None)
        except av.error.FFmpegError as exc:
            report.read_error = str(exc)
            log.warning("reading stopped at %.2f s: %s", last, exc)
            return
        if packet is None:
            return
        try:
            frames = packet.decode()
        except av.error.FFmpegError:
            pts, base = packet.pts, packet.time_base
            yield (float(pts * base) if pts is not None and base else last + src_step), None
            continue
        for frame in frames:
            last = float(frame.time) if frame.time is not None else count * src_step
            count += 1
            yield last, frame


def first_timestamp(path: str | Path) -> float:
    """Timestamp (s) of the recording's first decodable frame."""
    container = open_container(Path(path))
    try:
        stream = _video_stream(container)
        for t, frame in _decode(container, stream, 0.0, DecodeReport()):
            if frame is not None:
                return t
    finally:
        container.close()
    raise UndecodableVideoError(
        "The video track could not be decoded. The file may be damaged; "
        "export the recording again and upload that."
    )


ENDS_EARLY = "The file ends early"
DAMAGED = "The video is damaged"


def integrity_warnings(info: MediaInfo, report: DecodeReport, max_ranges: int = 4) -> list[str]:
    """Sentences for the user about a damaged recording (none for a whole one).

    Compares what decoding found (``report`` of a complete pass) with what the container
    states: a file whose frames stop well before its stated duration "ends early"; packets
    that would not decode, or a run of missing frames, are reported with their time range.

    Args:
        info: the recording's ``probe`` result.
        report: filled by a complete ``iter_frames`` pass over it.
        max_ranges: damaged ranges listed by time (the rest counted).
    """
    if not report.complete or report.last_time_s is None:
        return []
    out: list[str] = []
    src_step = 1.0 / info.fps if info.fps > 0 else 1.0 / TIMELINE_FPS
    end = report.last_time_s + src_step
    stated = info.duration_s
    missing = info.frame_count - report.frames if info.frame_count > report.frames else 0
    if (
        not info.duration_measured
        and math.isfinite(stated)
        and stated - end > max(0.5, 3 * src_step)
    ):
        counts = f" ({report.frames} of {info.frame_count} frames)" if missing else ""
        out.append(
            f"{ENDS_EARLY} at {end:.1f} s of {stated:.1f} s{counts}: it was probably cut off "
            f"while copying or uploading, and the results cover only the first {end:.1f} s. "
            "Upload the complete recording if you have it."
        )
        missing = 0
    damaged = [(a, b) for a, b in report.damaged if a < end]
    if damaged:
        spans = ", ".join(f"{a:.1f}–{b:.1f} s" for a, b in damaged[:max_ranges])
        more = f" and {len(damaged) - max_ranges} more places" if len(damaged) > max_ranges else ""
        counts = f" ({missing} of {info.frame_count} frames unreadable)" if missing else ""
        out.append(
            f"{DAMAGED} at {spans}{more}{counts}: the movement there is missing from the "
            "results. Check the recording, or export it again and upload that."
        )
    return out


def _to_rgb(frame: av.VideoFrame, rotation_deg: int, scale: float = 1.0) -> np.ndarray:
    if scale < 1.0:
        w, h = round(frame.width * scale), round(frame.height * scale)
        rgb = frame.to_ndarray(width=w, height=h, format="rgb24", interpolation="AREA")
    else:
        rgb = frame.to_ndarray(format="rgb24")
    # Rows can be padded (odd widths); models want one contiguous block.
    return np.ascontiguousarray(_rotate(rgb, rotation_deg))
