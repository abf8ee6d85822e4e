"""Stages 1-4 end to end for one recording: video -> (calibration) -> pose -> kinematics.

The pose stage is the slow part, so the resampled timeline is cut into one contiguous chunk per
worker process; each process decodes its own chunk (seeking to the keyframe before it) and runs
its own trackers, created once per process. Progress is a shared frame counter.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from worker.pipeline import video
from worker.pipeline.errors import NoPersonError, PoseError
from worker.pipeline.kinematics import Angles, KinematicsParams, compute_angles
from worker.pipeline.pose.base import BODY_INDEX, Hand, PoseFrame, PoseSequence, create_estimator

log = logging.getLogger(__name__)

Progress = Callable[[str, float], None]
PREVIEW_CANDIDATES = 12
PREVIEW_MAX_SIDE = 720


@dataclass(frozen=True)
class AnalysisParams:
    """Everything `analyze` needs besides the file.

    Attributes:
        video: acceptance and resampling rules.
        kinematics: tracking thresholds.
        backend: pose backend name (see ``pose.base.available_backends``).
        backend_options: keyword options for that backend's factory.
        workers: pose processes; 0 = one per CPU core.
    """

    video: video.VideoParams = field(default_factory=video.VideoParams)
    kinematics: KinematicsParams = field(default_factory=KinematicsParams)
    backend: str = "mediapipe"
    backend_options: tuple[tuple[str, Any], ...] = ()
    workers: int = 0


@dataclass(frozen=True)
class Calibration:
    """Camera orientation used for gravity alignment.

    Attributes:
        pitch_deg: optical axis below horizontal; roll_deg: about the optical axis.
        method: "given", "uncalibrated", or a calibration method name.
        confidence: in [0, 1]; 0 when uncalibrated.
    """

    pitch_deg: float | None
    roll_deg: float = 0.0
    method: str = "uncalibrated"
    confidence: float = 0.0
    details: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Analysis:
    """Result of `analyze`: the media facts, poses, angles, previews and warnings."""

    info: video.MediaInfo
    pose: PoseSequence
    angles: Angles
    calibration: Calibration
    previews: list[tuple[int, np.ndarray]]
    warnings: list[str]
    backend_version: str


# ---- per-process state for the pose workers -------------------------------------------------

_estimators: dict[tuple[str, tuple[tuple[str, Any], ...]], Any] = {}
_counter: Any = None


def _init_worker(counter: Any) -> None:
    global _counter
    _counter = counter


def _estimator(backend: str, options: tuple[tuple[str, Any], ...]) -> Any:
    key = (backend, options)
    if key not in _estimators:
        _estimators[key] = create_estimator(backend, **dict(options))
    return _estimators[key]


def _preview_copy(rgb: np.ndarray) -> np.ndarray:
    import cv2

    h, w = rgb.shape[:2]
    scale = PREVIEW_MAX_SIDE / max(h, w)
    if scale >= 1:
        return rgb.copy()
    return cv2.resize(rgb, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)


def _pose_chunk(
    path: str,
    info: video.MediaInfo,
    vparams: video.VideoParams,
    start: int,
    stop: int | None,
    t0: float,
    hand: Hand,
    backend: str,
    options: tuple[tuple[str, Any], ...],
    preview_every: int,
) -> tuple[list[tuple[int, float, PoseFrame]], list[tuple[int, np.ndarray]], str]:
    est = _estimator(backend, options)
    est.reset()
    out: list[tuple[int, float, PoseFrame]] = []
    previews: list[tuple[int, np.ndarray]] = []
    for frame in video.iter_frames(path, info, vparams, start, stop, t0):
        out.append((frame.index, frame.time_s, est.estimate(frame.rgb, hand)))
        if frame.index % preview_every == preview_every // 2:
            previews.append((frame.index, _preview_copy(frame.rgb)))
        if _counter is not None:
            with _counter.get_lock():
                _counter.value += 1
    return out, previews, str(est.version)


def _n_workers(requested: int) -> int:
    if mp.current_process().daemon:
        return 1  # a daemonic process (e.g. a Celery prefork child) may not start children
    return requested if requested > 0 else max(1, os.cpu_count() or 1)


def estimate_poses(
    path: str | Path,
    info: video.MediaInfo,
    hand: Hand,
    params: AnalysisParams,
    progress: Progress | None = None,
) -> tuple[PoseSequence, list[tuple[int, np.ndarray]], str]:
    """Run the pose backend over the resampled video, in parallel chunks.

    Returns:
        (poses, preview frames [(index, rgb (h, w, 3) uint8 at ≤720 px)], backend version).
    """
    total = max(video.expected_frame_count(info, params.video), 1)
    workers = min(_n_workers(params.workers), max(1, total // 44))  # ≥ 2 s per chunk
    t0 = video.stream_t0(path)
    bounds = [round(i * total / workers) for i in range(workers + 1)]
    preview_every = max(1, total // PREVIEW_CANDIDATES)
    jobs = [
        (str(path), info, params.video, bounds[i], bounds[i + 1] if i < workers - 1 else None,
         t0, hand, params.backend, params.backend_options, preview_every)
        for i in range(workers)
    ]  # fmt: skip
    ctx = mp.get_context("spawn")
    counter = ctx.Value("i", 0)
    results: list[Any] = []
    if workers == 1:
        _init_worker(counter)
        done = threading.Event()
        watcher = threading.Thread(target=_watch, args=(counter, total, progress, done))
        watcher.start()
        try:
            results = [_pose_chunk(*jobs[0])]
        finally:
            done.set()
            watcher.join()
            _init_worker(None)
    else:
        with ProcessPoolExecutor(workers, ctx, initializer=_init_worker, initargs=(counter,)) as ex:
            futures = [ex.submit(_pose_chunk, *job) for job in jobs]
            done = threading.Event()
            watcher = threading.Thread(target=_watch, args=(counter, total, progress, done))
            watcher.start()
            try:
                results = [f.result() for f in futures]
            finally:
                done.set()
                watcher.join()
    frames = sorted((f for chunk, _, _ in results for f in chunk), key=lambda f: f[0])
    previews = [p for _, chunk_previews, _ in results for p in chunk_previews]
    version = results[0][2]
    seq = PoseSequence.stack(
        ((t, pf) for _, t, pf in frames), hand, params.backend, (info.width, info.height)
    )
    if progress:
        progress("pose", 1.0)
    return seq, previews, version


def _watch(counter: Any, total: int, progress: Progress | None, done: threading.Event) -> None:
    while progress is not None and not done.wait(0.5):
        progress("pose", min(counter.value / total, 0.999))


def analyze(
    path: str | Path,
    hand: Hand,
    params: AnalysisParams | None = None,
    calibration: Calibration | None = None,
    progress: Progress | None = None,
) -> Analysis:
    """Analyse one recording of the tested ``hand``.

    Args:
        path: the video file.
        hand: "left" or "right", the hand doing the test.
        params: stage parameters.
        calibration: camera pitch/roll; ``None`` = uncalibrated (pitch 0, flagged).
        progress: called as ``progress(stage, fraction)``.

    Raises:
        VideoError subclasses for bad files; NoPersonError when nobody is ever found;
        PoseError when the tested hand is never tracked.
    """
    params = params or AnalysisParams()
    calibration = calibration or Calibration(pitch_deg=None)
    if progress:
        progress("video", 0.0)
    info = video.probe(path, params.video)
    pose, previews, version = estimate_poses(path, info, hand, params, progress)
    if len(pose) == 0:
        raise PoseError("No frames could be analysed in this video.")
    person = np.isfinite(pose.body_world).all(axis=(1, 2))
    if not person.any():
        raise NoPersonError(
            "No person was found in the video. Film the patient from the front, seated at the "
            "table with the box, upper body and both hands in view."
        )
    if progress:
        progress("kinematics", 0.0)
    angles = compute_angles(pose, calibration.pitch_deg, calibration.roll_deg, params.kinematics)
    if not angles.valid.any():
        raise PoseError(
            f"The patient's {hand} hand and arm were never tracked together. Check that the "
            f"{hand} hand was the one tested and that it stays in view."
        )
    return Analysis(
        info=info,
        pose=pose,
        angles=angles,
        calibration=calibration,
        previews=sorted(previews, key=lambda p: p[0]),
        warnings=collect_warnings(pose, angles, calibration),
        backend_version=version,
    )


def collect_warnings(pose: PoseSequence, angles: Angles, calibration: Calibration) -> list[str]:
    """Plain-language warnings a therapist should see next to the result."""
    warnings: list[str] = []
    if not angles.calibrated:
        warnings.append(
            "Uncalibrated: camera pitch unknown, so the trunk angle is relative to the camera, "
            "not to gravity."
        )
    elif calibration.confidence < 0.5:
        warnings.append(
            f"Low-confidence calibration ({calibration.method}, {calibration.confidence:.2f}); "
            "check the box outline or calibrate by hand."
        )
    frac = float(angles.valid.mean()) if len(angles.valid) else 0.0
    if frac < 0.5:
        warnings.append(
            f"Only {frac:.0%} of frames were fully tracked; the arm or hand was often out of view "
            "or hidden. Results rest on few frames."
        )
    other = sum(n.startswith("another person") for n in pose.notes)
    if other > 0.05 * len(pose):
        warnings.append(f"Another person was in view in {other} frames; those frames are excluded.")
    wrong = wrong_hand_suspected(pose)
    if wrong:
        warnings.append(wrong)
    return warnings


def wrong_hand_suspected(pose: PoseSequence) -> str | None:
    """A warning when the other wrist travelled much further than the tested one."""

    def path_len(side: str) -> float:
        xy = pose.body_image[:, BODY_INDEX[f"{side}_wrist"]]
        steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        return float(np.nansum(steps))

    other = "left" if pose.hand == "right" else "right"
    tested_len, other_len = path_len(pose.hand), path_len(other)
    if other_len > 2.0 * tested_len and other_len > 0:
        return (
            f"The {other} hand moved {other_len / max(tested_len, 1e-6):.1f}× more than the "
            f"{pose.hand} hand: was the {other} hand the one tested? If so, re-run with that hand."
        )
    return None
