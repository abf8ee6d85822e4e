"""Damaged recordings are analysed as far as they go and never finish silently: a truncated
file says where it ends, a corrupted middle is reported with its time range, a raw H.264 stream
(no container duration) has its duration measured so the limits hold; nothing NaN is written."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.clips import make_clip
from tests.skeletons import camera_sequence, random_angles
from worker.pipeline import analysis, artifacts, decode, video
from worker.pipeline.analyze_file import analyze_file
from worker.pipeline.camera import Calibration
from worker.pipeline.errors import VideoTooLongError, VideoTooShortError
from worker.pipeline.pose.base import PoseFrame

# ---- damaged files: decoded as far as they go, never silently --------------------------


def _noise_frames(n: int = 6) -> list[np.ndarray]:
    """Frames that compress badly, so a clip's bytes spread evenly over its duration."""
    rng = np.random.default_rng(1)
    blocks = [rng.integers(0, 255, (30, 40, 3), dtype=np.uint8) for _ in range(n)]
    return [np.kron(b, np.ones((8, 8, 1), dtype=np.uint8)) for b in blocks]  # (240, 320, 3)


@pytest.fixture(scope="module")
def damaged(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A whole 10 s clip (index at the front, as phones' exports have it), the same cut off at
    60 % of its bytes, with 10 % of its bytes in the middle overwritten, and as a raw H.264
    stream (no container, so no duration)."""
    import shutil
    import subprocess

    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        pytest.skip("ffmpeg not installed (scripts/install.sh --test installs it)")
    d = tmp_path_factory.mktemp("damaged")
    src = make_clip(d / "src.mp4", duration_s=10.0, fps=22.0, frames=_noise_frames())
    whole = d / "whole.mp4"
    subprocess.run([ffmpeg, "-loglevel", "error", "-y", "-i", str(src), "-c", "copy",
                    "-movflags", "+faststart", str(whole)], check=True)  # fmt: skip
    data = whole.read_bytes()
    cut = d / "cut.mp4"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    corrupt = bytearray(data)
    rng = np.random.default_rng(2)
    lo, hi = int(len(data) * 0.45), int(len(data) * 0.55)
    corrupt[lo:hi] = rng.integers(0, 255, hi - lo, dtype=np.uint8).tobytes()
    (d / "corrupt.mp4").write_bytes(bytes(corrupt))
    raw = d / "raw.h264"
    subprocess.run([ffmpeg, "-loglevel", "error", "-y", "-i", str(src), "-c", "copy",
                    "-bsf:v", "h264_mp4toannexb", "-f", "h264", str(raw)], check=True)  # fmt: skip
    return {"whole": whole, "cut": cut, "corrupt": d / "corrupt.mp4", "raw": raw}


def _decode_all(path: Path) -> tuple[video.MediaInfo, list[decode.Frame], decode.DecodeReport]:
    info = video.probe(path)
    report = decode.DecodeReport()
    frames = list(decode.iter_frames(path, info, report=report))
    return info, frames, report


def _overwritten_times(path: Path, lo: float, hi: float) -> tuple[float, float]:
    """First and last timestamp (s) of the packets in the bytes ``lo``..``hi`` of the file."""
    import av

    size = path.stat().st_size
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        hit = [
            float(p.pts * p.time_base)
            for p in container.demux(stream)
            if p.pts is not None
            and p.time_base is not None
            and p.pos is not None
            and p.pos + p.size > lo * size
            and p.pos < hi * size
        ]
    return min(hit), max(hit)


def test_whole_file_decodes_without_warnings(damaged: dict[str, Path]) -> None:
    info, frames, report = _decode_all(damaged["whole"])
    assert len(frames) == 220 and report.complete and report.damaged == []
    assert report.frames == info.frame_count == 220
    assert decode.integrity_warnings(info, report) == []


def test_truncated_file_says_where_it_ends(damaged: dict[str, Path]) -> None:
    info, frames, report = _decode_all(damaged["cut"])
    assert info.duration_s == pytest.approx(10.0, abs=0.1)  # what the container states
    end = frames[-1].source_time_s + 1 / 22
    assert 3.0 < end < 8.0 and report.complete
    [warning] = decode.integrity_warnings(info, report)
    assert warning.startswith(f"{decode.ENDS_EARLY} at {end:.1f} s of 10.0 s")
    assert f"({report.frames} of 220 frames)" in warning


def test_corrupted_middle_is_reported_with_its_time_range(damaged: dict[str, Path]) -> None:
    info, frames, report = _decode_all(damaged["corrupt"])
    assert frames[-1].time_s > 9.5  # decoding went on past the damage
    assert 0 < report.frames < 220
    [(start, stop)] = report.damaged
    lo, hi = _overwritten_times(damaged["whole"], 0.45, 0.55)
    # the range starts at the damage and lasts until decoding recovers (the next keyframe)
    assert lo - 0.2 < start < hi and hi < stop < hi + 2.0
    [warning] = decode.integrity_warnings(info, report)
    assert warning.startswith(f"{decode.DAMAGED} at {start:.1f}–{stop:.1f} s")
    assert f"({220 - report.frames} of 220 frames unreadable)" in warning


def test_raw_h264_stream_has_its_duration_measured(damaged: dict[str, Path]) -> None:
    import json

    info = video.probe(damaged["raw"])
    assert info.duration_measured and info.fps > 0
    assert info.duration_s == pytest.approx(220 / info.fps, abs=0.1)  # 220 frames, at its rate
    json.dumps(info.as_dict(), allow_nan=False)  # nothing NaN for a JSON column
    report = decode.DecodeReport()
    frames = list(decode.iter_frames(damaged["raw"], info, report=report))
    assert report.frames == 220
    assert abs(len(frames) - video.expected_frame_count(info, video.VideoParams())) <= 1
    assert decode.integrity_warnings(info, report) == []
    # one frame later in the stream: the raw stream cannot seek, so it is decoded up to there
    [frame] = decode.iter_frames(damaged["raw"], info, start_index=50, stop_index=51)
    assert frame.index == 50 and frame.source_time_s == pytest.approx(50 / 22, abs=0.5 / info.fps)
    # the length limit holds although the container states no duration
    with pytest.raises(VideoTooLongError, match="limit"):
        video.probe(damaged["raw"], video.VideoParams(max_duration_s=5.0))


def test_measured_duration_reads_no_further_than_the_limit(damaged: dict[str, Path]) -> None:
    assert video.measure_duration(damaged["raw"], 25.0, limit_s=2.0) < 3.5
    assert video.measure_duration(damaged["raw"], 25.0) == pytest.approx(220 / 25)


# ---- the analysis: warnings in summary.json and on the page --------------------------


class FixedPose:
    """A pose backend that sees the same tracked person in every frame (no models)."""

    name = "fixed-for-test"
    version = "1"

    def __init__(self) -> None:
        seq = camera_sequence([random_angles(np.random.default_rng(0))], 20.0)
        self.frame = PoseFrame(
            body_world=seq.body_world[0], body_image=seq.body_image[0],
            body_visibility=seq.body_visibility[0], hand_world=seq.hand_world[0],
            hand_image=seq.hand_image[0], hand_score=1.0,
        )  # fmt: skip

    def estimate(self, rgb: np.ndarray, hand: str) -> PoseFrame:
        return self.frame

    def reset(self) -> None:
        pass

    def close(self) -> None:
        pass


@pytest.fixture()
def fixed_pose(monkeypatch: pytest.MonkeyPatch) -> analysis.AnalysisParams:
    monkeypatch.setitem(analysis._estimators, (FixedPose.name, ()), FixedPose())
    return analysis.AnalysisParams(backend=FixedPose.name, workers=1)


def _analyse(path: Path, out: Path, params: analysis.AnalysisParams) -> dict[str, Any]:
    analyze_file(path, "right", out, params, given=Calibration(20.0, 0.0, "given", 1.0))
    raw = (out / artifacts.SUMMARY_JSON).read_text()
    assert "NaN" not in raw and "Infinity" not in raw
    summary: dict[str, Any] = json.loads(raw)
    return summary


def test_truncated_recording_finishes_with_a_warning(
    damaged: dict[str, Path], fixed_pose: analysis.AnalysisParams, tmp_path: Path
) -> None:
    summary = _analyse(damaged["cut"], tmp_path / "a", fixed_pose)
    [warning] = [w for w in summary["warnings"] if w.startswith(decode.ENDS_EARLY)]
    assert "of 10.0 s" in warning
    assert summary["decoding"]["complete"] and summary["decoding"]["frames"] < 220
    whole = _analyse(damaged["whole"], tmp_path / "b", fixed_pose)
    assert not [w for w in whole["warnings"] if w.startswith((decode.ENDS_EARLY, decode.DAMAGED))]


def test_corrupted_recording_finishes_with_the_damaged_range(
    damaged: dict[str, Path], fixed_pose: analysis.AnalysisParams, tmp_path: Path
) -> None:
    summary = _analyse(damaged["corrupt"], tmp_path / "a", fixed_pose)
    [warning] = [w for w in summary["warnings"] if w.startswith(decode.DAMAGED)]
    [[start, stop]] = summary["decoding"]["damaged"]
    assert f"{start:.1f}–{stop:.1f} s" in warning


def test_raw_h264_recording_is_analysed(
    damaged: dict[str, Path], fixed_pose: analysis.AnalysisParams, tmp_path: Path
) -> None:
    summary = _analyse(damaged["raw"], tmp_path / "a", fixed_pose)
    assert summary["media"]["duration_measured"] and summary["media"]["duration_s"] > 8
    assert summary["frames"]["total"] > 180


def test_file_cut_off_too_early_fails_saying_so(
    fixed_pose: analysis.AnalysisParams, tmp_path: Path
) -> None:
    whole = tmp_path / "whole.mp4"
    src = make_clip(tmp_path / "src.mp4", duration_s=6.0, fps=22.0, frames=_noise_frames())
    subprocess.run(["ffmpeg", "-loglevel", "error", "-y", "-i", str(src), "-c", "copy",
                    "-movflags", "+faststart", str(whole)], check=True)  # fmt: skip
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size // 4])
    with pytest.raises(VideoTooShortError, match=r"only .* s long.*The file ends early at"):
        analyze_file(cut, "right", tmp_path / "o", fixed_pose, given=Calibration(20.0))
    assert not (tmp_path / "o").exists()


def test_bbt_analyze_on_a_raw_h264_stream_is_one_clear_line(tmp_path: Path) -> None:
    """No person in view: the real pipeline runs to the pose stage and says so in one line
    (it used to die on "cannot convert float NaN to integer")."""
    clip = make_clip(tmp_path / "room.mp4", duration_s=3.5, size=(640, 360))
    raw = tmp_path / "room.h264"
    subprocess.run(["ffmpeg", "-loglevel", "error", "-y", "-i", str(clip), "-c", "copy",
                    "-bsf:v", "h264_mp4toannexb", "-f", "h264", str(raw)], check=True)  # fmt: skip
    proc = subprocess.run(
        [sys.executable, "-m", "app.cli", "analyze", str(raw), "--hand", "right",
         "--out", str(tmp_path / "o")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "No person" in errors[0], proc.stderr


def test_finite_json() -> None:
    value = {"d": float("nan"), "xs": (1.0, np.float32("inf")), "n": np.int64(3), "ok": True}
    assert artifacts.finite_json(value) == {"d": None, "xs": [1.0, None], "n": 3, "ok": True}
    assert artifacts.finite_json(np.array([1.0, np.nan])) == [1.0, None]
