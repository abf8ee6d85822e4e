"""A face-blurred copy of a recording: every frame's faces and heads blurred, H.264 in MP4.

Faces are tracked between detections so a face that turns or is half hidden for a moment stays
blurred: the face detectors (``faces.detect_faces``) run on every ``detect_every``-th frame
(the Haar cascades, slower, on every ``haar_every``-th), and each region found is blurred from
``hold_s`` before to ``hold_s`` after the frame it was found on, growing with the time since
(a head moves). The patient's head box from the analysis keypoints (``faces.head_box``), when
given, is added on every frame. The frames are the recording's own, upright, at its own frame
rate (``decode.iter_frames`` at the source rate, so a variable-rate phone video comes out
evenly timed); the sound is not copied (voices identify people too).
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from worker.pipeline import decode, faces, video

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class VideoBlurParams:
    """How a video's faces are followed and blurred.

    Attributes:
        detect_every: MediaPipe face detection on every n-th frame.
        haar_every: the Haar cascades on every n-th frame (a multiple of ``detect_every``;
            they take ~10× MediaPipe's time, and ``hold_s`` bridges the frames between).
        hold_s: a region found on one frame is blurred this long before and after it.
        grow_per_s: ...and grows by this fraction of its size on every side per second away.
        crf: H.264 quality (lower is better; 20 keeps the hands' detail for a new analysis).
        preset: x264 speed preset (encoding is about half of the time).
        faces: detector and blur settings.
    """

    detect_every: int = 5
    haar_every: int = 25
    hold_s: float = 1.0
    grow_per_s: float = 0.3
    crf: int = 20
    preset: str = "superfast"
    faces: faces.FaceBlurParams = field(default_factory=faces.FaceBlurParams)


@dataclass(frozen=True)
class HeadTrack:
    """The patient's head box over time (from the analysis keypoints).

    Attributes:
        times_s: (T,) seconds from the first frame (the analysis timeline).
        boxes: (T, 4) x0, y0, x1, y1 in the recording's upright pixels; NaN where unknown.
    """

    times_s: np.ndarray
    boxes: np.ndarray

    @classmethod
    def from_keypoints(cls, times_s: np.ndarray, body_image: np.ndarray) -> HeadTrack:
        """From (T,) times and (T, 8, 2) body keypoints in pixels."""
        boxes = np.full((len(times_s), 4), np.nan)
        for i, body in enumerate(body_image):
            b = faces.head_box(body)
            if b is not None:
                boxes[i] = b
        return cls(np.asarray(times_s, float), boxes)

    def at(self, t: float, window_s: float = 0.25) -> faces.Box | None:
        """The union of the head boxes within ``window_s`` of ``t`` (None when none)."""
        near = np.abs(self.times_s - t) <= window_s
        rows = self.boxes[near]
        rows = rows[np.isfinite(rows).all(axis=1)]
        if not len(rows):
            return None
        return (float(rows[:, 0].min()), float(rows[:, 1].min()), float(rows[:, 2].max()),
                float(rows[:, 3].max()))  # fmt: skip


@dataclass(frozen=True)
class BlurReport:
    """What ``blur_video`` did: frames written, frames with at least one region blurred, face
    detections made, and the seconds it took."""

    frames: int
    frames_blurred: int
    detections: int
    seconds: float

    def as_dict(self) -> dict[str, float | int]:
        return {"frames": self.frames, "frames_blurred": self.frames_blurred,
                "detections": self.detections, "seconds": round(self.seconds, 2)}  # fmt: skip


def _held(found: dict[int, list[faces.Box]], k: int, hold: int, fps: float,
          grow_per_s: float) -> list[faces.Box]:  # fmt: skip
    """The regions found within ``hold`` frames of frame ``k``, grown with the distance."""
    out = []
    for j, boxes in found.items():
        if abs(j - k) <= hold:
            out += [faces.grow_box(b, grow_per_s * abs(j - k) / fps) for b in boxes]
    return out


def blur_video(
    src: str | Path,
    dst: str | Path,
    heads: HeadTrack | None = None,
    params: VideoBlurParams | None = None,
    progress: Callable[[float], None] | None = None,
) -> BlurReport:
    """Write a face-blurred copy of the video ``src`` to ``dst`` (MP4, H.264, no sound).

    Args:
        src: the recording.
        dst: where the copy goes (overwritten).
        heads: the patient's head over time, blurred on every frame when given.
        params: tracking and blurring settings.
        progress: called with the fraction of frames written, now and then.

    Raises:
        PipelineError subclasses when ``src`` cannot be read.
    """
    import time

    params = params or VideoBlurParams()
    t_start = time.perf_counter()
    info = video.probe(src, video.VideoParams(min_duration_s=0.0, max_duration_s=1e9))
    fps = info.fps if info.fps > 0 else 25.0
    rate = Fraction(round(fps * 1000), 1000)
    hold = max(params.detect_every, round(params.hold_s * fps))
    vp = video.VideoParams(fps=fps, min_duration_s=0.0, max_duration_s=1e9)
    mp_only = replace(params.faces, haar=False)
    total = max(1, round(info.duration_s * fps))
    found: dict[int, list[faces.Box]] = {}
    pending: deque[decode.Frame] = deque()
    written = blurred = detections = 0
    with av.open(str(dst), "w") as out:
        stream = out.add_stream("libx264", rate=rate)
        # H.264 in 4:2:0 wants even sides: an odd last row/column is dropped
        w, h = info.width - info.width % 2, info.height - info.height % 2
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        stream.options = {"crf": str(params.crf), "preset": params.preset}

        def emit(f: decode.Frame) -> None:
            nonlocal written, blurred
            regions = _held(found, f.index, hold, fps, params.grow_per_s)
            head = heads.at(f.time_s) if heads is not None else None
            regions += [head] if head is not None else []
            rgb = faces.blur_boxes(f.rgb, regions, params.faces.blocks) if regions else f.rgb
            blurred += bool(regions)
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb[:h, :w]), format="rgb24")
            frame.pts = written
            for packet in stream.encode(frame):
                out.mux(packet)
            written += 1
            for j in [j for j in found if j < f.index - hold]:  # no longer needed
                del found[j]
            if progress and written % 50 == 0:
                progress(min(1.0, written / total))

        for f in decode.iter_frames(src, info, vp):
            if f.index % params.detect_every == 0:
                p = params.faces if f.index % params.haar_every == 0 else mp_only
                found[f.index] = [faces.grow_box(b, p.grow) for b in faces.detect_faces(f.rgb, p)]
                detections += len(found[f.index])
            pending.append(f)
            # a frame waits until the next detection after it has been made (look-ahead)
            while pending and pending[0].index <= f.index - params.detect_every:
                emit(pending.popleft())
        while pending:
            emit(pending.popleft())
        for packet in stream.encode():
            out.mux(packet)
    report = BlurReport(written, blurred, detections, time.perf_counter() - t_start)
    log.info("face-blurred copy: %d frames, %d with faces, %.1f s", written, blurred,
             report.seconds)  # fmt: skip
    return report
