"""Make small test videos with known content (PyAV encoders: H.264, HEVC, VP9)."""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Sequence
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np

CODECS = {"h264": ("libx264", "mp4"), "hevc": ("libx265", "mp4"), "vp9": ("libvpx-vp9", "webm")}


def pattern_frame(i: int, width: int, height: int) -> np.ndarray:
    """(H, W, 3) uint8: a red block in the top-left corner, brightness encodes the frame number."""
    img = np.full((height, width, 3), 40 + (i * 7) % 200, dtype=np.uint8)
    img[: height // 4, : width // 4] = (255, 0, 0)
    return img


def make_clip(
    path: Path,
    duration_s: float = 4.0,
    fps: float = 30.0,
    size: tuple[int, int] = (320, 240),
    codec: str = "h264",
    times_s: Sequence[float] | None = None,
    frames: Sequence[np.ndarray] | None = None,
    keyint: int | None = None,
) -> Path:
    """Encode a clip. ``times_s`` gives explicit (variable) frame timestamps; ``frames`` real
    RGB frames to use (cycled) instead of the pattern; ``keyint`` (h264) a keyframe exactly
    every that many frames (x264's default: at most every 250, and at scene cuts)."""
    encoder, _ = CODECS[codec]
    width, height = size
    if times_s is None:
        times_s = [i / fps for i in range(round(duration_s * fps))]
    tb = Fraction(1, 1000)
    with av.open(str(path), "w") as out:
        stream = out.add_stream(encoder, rate=round(fps))
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        stream.time_base = tb
        stream.codec_context.time_base = tb
        # one thread and the colour conversion done here: the same frames give the same
        # pixels on every run (multi-threaded x264, and libswscale's first conversion in a
        # process, decoded up to 53 grey levels apart; see tests/pipeline/people_clips.write)
        if codec == "hevc":
            stream.options = {"x265-params": "log-level=error:pools=1:frame-threads=1"}
        else:
            stream.options = {"threads": "1"}
            if keyint is not None:
                stream.options |= {"x264-params": f"keyint={keyint}:min-keyint={keyint}:scenecut=0"}
        for i, t in enumerate(times_s):
            rgb = frames[i % len(frames)] if frames is not None else pattern_frame(i, width, height)
            yuv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2YUV_I420)
            frame = av.VideoFrame.from_ndarray(yuv, format="yuv420p")
            frame.pts = round(t / tb)
            frame.time_base = tb
            for packet in stream.encode(frame):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    return path


def with_rotation(src: Path, dst: Path, degrees: int) -> Path:
    """Copy ``src`` with a rotation flag (as phones write for portrait video); needs ffmpeg."""
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        import pytest

        pytest.skip("ffmpeg not installed (scripts/install.sh --test installs it)")
    subprocess.run(
        [ffmpeg, "-loglevel", "error", "-y", "-i", str(src), "-c", "copy",
         "-metadata:s:v:0", f"rotate={degrees}", str(dst)],
        check=True,
    )  # fmt: skip
    return dst
