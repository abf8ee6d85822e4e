"""Video stage: formats, rotation, resampling by timestamps, and every documented rejection."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.clips import CODECS, make_clip, with_rotation
from worker.pipeline import decode, video
from worker.pipeline.errors import (
    NoFramesError,
    NotAVideoError,
    UndecodableVideoError,
    UnsupportedResolutionError,
    VideoTooLongError,
    VideoTooShortError,
)


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_clip(tmp_path_factory.mktemp("v") / "clip.mp4", duration_s=4.0, fps=30.0)


@pytest.mark.parametrize("codec", sorted(CODECS))
def test_codecs_decode_and_resample_to_22_fps(tmp_path: Path, codec: str) -> None:
    path = make_clip(tmp_path / f"c.{CODECS[codec][1]}", duration_s=4.0, fps=30.0, codec=codec)
    info = video.probe(path)
    assert info.codec == codec
    assert (info.width, info.height) == (320, 240)
    assert info.duration_s == pytest.approx(4.0, abs=0.1)
    frames = list(decode.iter_frames(path, info))
    assert len(frames) == 88  # 4 s × 22 fps
    assert [f.index for f in frames] == list(range(88))
    np.testing.assert_allclose([f.time_s for f in frames], np.arange(88) / 22.0)
    assert frames[0].rgb.shape == (240, 320, 3) and frames[0].rgb.dtype == np.uint8


def test_resampling_picks_the_nearest_source_frame(clip: Path) -> None:
    info = video.probe(clip)
    for f in decode.iter_frames(clip, info):
        # 30 fps source: the picked frame is within half a source interval of the target.
        assert abs(f.source_time_s - f.time_s) <= 0.5 / 30 + 1e-6


def test_variable_frame_rate_is_resampled_by_timestamp(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    # Irregular gaps between 20 and 50 ms, as phones write under load.
    times = np.cumsum(np.r_[0.0, rng.uniform(0.02, 0.05, 150)])
    path = make_clip(tmp_path / "vfr.mp4", times_s=times.tolist(), fps=30)
    info = video.probe(path)
    frames = list(decode.iter_frames(path, info))
    expected = int(np.floor(times[-1] * 22)) + 1
    assert abs(len(frames) - expected) <= 1
    picked = np.array([f.source_time_s for f in frames])
    targets = np.array([f.time_s for f in frames])
    nearest = np.abs(times[None, :] - targets[:, None]).min(axis=1)
    np.testing.assert_allclose(np.abs(picked - targets), nearest, atol=2e-3)


@pytest.mark.parametrize(("degrees", "red_corner"), [(90, "bottom-left"), (270, "top-right"),
                                                     (180, "bottom-right")])  # fmt: skip
def test_rotation_flag_is_honoured(
    clip: Path, tmp_path: Path, degrees: int, red_corner: str
) -> None:
    rotated = with_rotation(clip, tmp_path / f"r{degrees}.mp4", degrees)
    info = video.probe(rotated)
    assert info.rotation_deg == degrees
    rgb = next(decode.iter_frames(rotated, info)).rgb
    h, w = rgb.shape[:2]
    assert (info.width, info.height) == (w, h) == ((240, 320) if degrees != 180 else (320, 240))
    ys, xs = np.nonzero((rgb[..., 0] > 200) & (rgb[..., 1] < 60))
    corner = (
        ("top" if ys.mean() < h / 2 else "bottom")
        + "-"
        + ("left" if xs.mean() < w / 2 else "right")
    )
    # The red block is drawn top-left; a 90° flag means the player turns it anticlockwise.
    assert corner == red_corner


def test_chunks_match_the_whole(clip: Path) -> None:
    info = video.probe(clip)
    whole = [(f.index, f.source_time_s) for f in decode.iter_frames(clip, info)]
    parts = [
        (f.index, f.source_time_s)
        for start, stop in ((0, 30), (30, 61), (61, None))
        for f in decode.iter_frames(clip, info, start_index=start, stop_index=stop)
    ]
    assert parts == whole


def test_frames_are_streamed_not_loaded(clip: Path) -> None:
    info = video.probe(clip)
    it = decode.iter_frames(clip, info)
    first = next(it)
    assert first.index == 0  # a generator: nothing past the first frame decoded yet
    it.close()


def test_not_a_video(tmp_path: Path) -> None:
    p = tmp_path / "notes.mp4"
    p.write_text("this is a text file, not a recording\n" * 50)
    with pytest.raises(NotAVideoError, match="not a video"):
        video.probe(p)


def test_empty_file(tmp_path: Path) -> None:
    p = tmp_path / "empty.mp4"
    p.write_bytes(b"")
    with pytest.raises(NotAVideoError, match="empty"):
        video.probe(p)


def test_image_file_is_not_accepted_as_a_video_track(tmp_path: Path) -> None:
    import cv2

    p = tmp_path / "photo.png"
    cv2.imwrite(str(p), np.zeros((240, 320, 3), np.uint8))
    with pytest.raises((NotAVideoError, VideoTooShortError)):
        video.probe(p)


def test_truncated_file(clip: Path, tmp_path: Path) -> None:
    p = tmp_path / "cut.mp4"
    data = clip.read_bytes()
    p.write_bytes(data[: len(data) // 3])
    with pytest.raises((NotAVideoError, UndecodableVideoError, NoFramesError)) as exc:
        info = video.probe(p)
        list(decode.iter_frames(p, info))
    assert exc.value.reason


def test_audio_only_file_has_no_video_track(tmp_path: Path) -> None:
    import av

    p = tmp_path / "sound.m4a"
    with av.open(str(p), "w") as out:
        stream = out.add_stream("aac", rate=16000)
        frame = av.AudioFrame.from_ndarray(np.zeros((1, 1024), np.float32), format="fltp",
                                           layout="mono")  # fmt: skip
        frame.sample_rate = 16000
        for _ in range(20):
            for packet in stream.encode(frame):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    with pytest.raises(NotAVideoError, match="no video track"):
        video.probe(p)


def test_too_short(tmp_path: Path) -> None:
    p = make_clip(tmp_path / "short.mp4", duration_s=2.0)
    with pytest.raises(VideoTooShortError, match="at least 3 s"):
        video.probe(p)


def test_too_long_is_configurable(clip: Path) -> None:
    with pytest.raises(VideoTooLongError, match="limit"):
        video.probe(clip, video.VideoParams(max_duration_s=3.5))


def test_unsupported_resolution(tmp_path: Path) -> None:
    p = make_clip(tmp_path / "tiny.mp4", size=(96, 64))
    with pytest.raises(UnsupportedResolutionError, match="96×64"):
        video.probe(p)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(NotAVideoError, match="does not exist"):
        video.probe(tmp_path / "nope.mp4")


def test_max_side_shrinks_frames_by_the_reported_scale(clip: Path, tmp_path: Path) -> None:
    rotated = with_rotation(clip, tmp_path / "r.mp4", 90)
    info = video.probe(rotated)
    frame = next(decode.iter_frames(rotated, info, max_side=160))
    assert frame.rgb.shape == (160, 120, 3) and frame.scale == pytest.approx(0.5)
    ys, xs = np.nonzero((frame.rgb[..., 0] > 200) & (frame.rgb[..., 1] < 60))
    assert ys.mean() > 80 and xs.mean() < 60  # still upright: block bottom-left
    same = next(decode.iter_frames(clip, video.probe(clip), max_side=4000))
    assert same.scale == 1.0 and same.rgb.shape == (240, 320, 3)


def test_calibration_frames_come_from_keyframes_when_there_are_enough(tmp_path: Path) -> None:
    """Calibration's sampled frames are the keyframes nearest the sampled times (only those
    decoded) when a phone-like stream has one every few frames; each is the right picture
    (the pattern's grey level names its source frame)."""
    from tests.clips import pattern_frame
    from worker.pipeline.calibration.frames import SamplingParams, read_frames, sample_indices

    path = make_clip(tmp_path / "gop.mp4", duration_s=12.0, fps=30.0, keyint=10)
    info = video.probe(path)
    got = read_frames(path, info, SamplingParams())
    wanted = sample_indices(info.duration_s, SamplingParams())
    assert len(got) >= 0.8 * len(wanted) and [k for k, _ in got] == sorted({k for k, _ in got})
    for k, rgb in got:
        source = round(k / 22 * 30 / 10) * 10  # a keyframe: every 10th source frame
        assert abs(k / 22 - source / 30) <= 0.5 / 22
        grey = float(pattern_frame(source, 320, 240)[200:, 200:].mean())
        assert abs(float(rgb[200:, 200:].mean()) - grey) < 6
        assert min(abs(k - w) for w in wanted) <= 0.2 * 22  # near a sampled time


def test_calibration_frames_are_decoded_when_keyframes_are_rare(tmp_path: Path) -> None:
    from worker.pipeline.calibration.frames import SamplingParams, read_frames, sample_indices

    path = make_clip(tmp_path / "rare.mp4", duration_s=12.0, fps=30.0, keyint=250)
    info = video.probe(path)
    keyframes = decode.keyframes_near(path, info, [1.0, 5.0, 11.0])
    assert [round(t, 2) for t, _ in keyframes] == [0.0, 8.33]  # frames 0 and 250
    got = read_frames(path, info, SamplingParams())
    assert len(got) == len(sample_indices(info.duration_s, SamplingParams()))  # every frame read
