"""Stages 1-4 end to end for one recording: video -> (calibration) -> pose -> kinematics.

The pose stage is the slow part. It uses the machine's cores by overlapping work on one frame
stream: a decode thread runs ahead of the models, and the default backend runs its body and hand
models concurrently. Every model sees every frame in order, so tracking is never restarted
(cutting the video into parallel chunks was tried: trackers restarted mid-clip changed the
hand solution on real footage).
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from worker.pipeline import decode, people, video
from worker.pipeline.camera import Calibration
from worker.pipeline.errors import NoPersonError, PoseError, VideoTooShortError
from worker.pipeline.faces import FaceBlurParams
from worker.pipeline.kinematics import Angles, KinematicsParams, compute_angles
from worker.pipeline.pose.base import (
    Hand,
    PoseEstimator,
    PoseFrame,
    PoseSequence,
    create_estimator,
)
from worker.pipeline.pose.follow import PatientView, find_people, patient_view
from worker.pipeline.pose.selection import bridge_hand_gaps
from worker.pipeline.result_warnings import collect_warnings, frame_rate_warning

log = logging.getLogger(__name__)

Progress = Callable[[str, float], None]
T = TypeVar("T")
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
        workers: 1 = decode and infer in the calling thread only (for debugging); otherwise
            decoding runs ahead in its own thread.
        model_max_side: frames are shrunk to this long side (px) before the models, which
            resize to 256 px (Pose) and 224 px crops (Hands) internally anyway; keypoints are
            reported in the recording's own pixels. ``None`` = full size.
        people: find everyone on ``people_samples`` sampled frames, choose the patient and feed
            the models the patient only (``worker.pipeline.people``, ``pose.follow``).
        person: the user's choice of patient, an index into people.json's people.
        person_at: the user's choice as a point (x, y) in recording px.
        max_hand_gap_frames: hand gaps up to this many frames are interpolated (marked in the
            notes, never valid).
        faces: how faces are blurred in every picture written (default: on).
    """

    video: video.VideoParams = field(default_factory=video.VideoParams)
    kinematics: KinematicsParams = field(default_factory=KinematicsParams)
    backend: str = "mediapipe"
    backend_options: tuple[tuple[str, Any], ...] = ()
    workers: int = 0
    model_max_side: int | None = 1280
    people: bool = True
    people_samples: int = 6
    person: int | None = None
    person_at: tuple[float, float] | None = None
    max_hand_gap_frames: int = 3
    faces: FaceBlurParams = field(default_factory=FaceBlurParams)


@dataclass(frozen=True)
class Analysis:
    """Result of `analyze`: the media facts, poses, angles, previews and warnings; ``decoding``
    is what decoding the file found (``decode.DecodeReport``), kept in summary.json."""

    info: video.MediaInfo
    pose: PoseSequence
    angles: Angles
    calibration: Calibration
    previews: list[tuple[int, np.ndarray]]
    warnings: list[str]
    backend_version: str
    decoding: decode.DecodeReport | None = None
    people: people.PeopleResult | None = None


# Models are slow to create: one estimator per (backend, options) per process, reused.
_estimators: dict[tuple[str, tuple[tuple[str, Any], ...]], PoseEstimator] = {}


def get_estimator(backend: str, options: tuple[tuple[str, Any], ...] = ()) -> PoseEstimator:
    """The process-wide estimator for this backend (created on first use)."""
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


_DONE = object()


def prefetch(items: Iterator[T], depth: int = 4) -> Iterator[T]:
    """Run an iterator in a background thread, ``depth`` items ahead.

    Decoding (FFmpeg) releases the GIL, so the next frames decode while the models run.
    Exceptions in the producer are re-raised in the consumer; closing the consumer stops it.
    """
    q: queue.Queue[Any] = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def produce() -> None:
        try:
            for item in items:
                while not stop.is_set():
                    try:
                        q.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put(_DONE)
        except BaseException as exc:  # handed to the consumer
            q.put(exc)

    thread = threading.Thread(target=produce, name="decode", daemon=True)
    thread.start()
    try:
        while True:
            item = q.get()
            if item is _DONE:
                return
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        thread.join(timeout=5)


def estimate_poses(
    path: str | Path,
    info: video.MediaInfo,
    hand: Hand,
    params: AnalysisParams,
    progress: Progress | None = None,
    report: decode.DecodeReport | None = None,
    view: PatientView | None = None,
) -> tuple[PoseSequence, list[tuple[int, np.ndarray]], str]:
    """Run the pose backend over every resampled frame, in time order.

    Decoding runs one thread ahead of the models; the MediaPipe backend runs Pose and Hands in
    two threads. Frames are never all in memory: only a few preview copies are kept.
    ``report`` is filled with what decoding found (damaged packets, where the frames end).
    With a ``view``, the models see the patient's crop only, and a frame whose skeleton is not
    the patient's is emptied with the reason (``pose.follow``).

    Returns:
        (poses, preview frames [(index, rgb (h, w, 3) uint8 at ≤720 px)], backend version).
    """
    total = max(video.expected_frame_count(info, params.video), 1)
    preview_every = max(1, total // PREVIEW_CANDIDATES)
    est = get_estimator(params.backend, params.backend_options)
    est.reset()
    out: list[tuple[float, PoseFrame]] = []
    previews: list[tuple[int, np.ndarray]] = []
    frames = decode.iter_frames(
        path, info, params.video, max_side=params.model_max_side, report=report
    )
    for frame in prefetch(frames) if params.workers != 1 else frames:
        rgb, offset = view.prepare(frame.rgb, frame.scale) if view else (frame.rgb, 0.0)
        pf = est.estimate(rgb, hand)
        if frame.scale != 1.0 or view:  # image keypoints back into the recording's pixels
            pf = replace(pf, body_image=(pf.body_image + offset) / frame.scale,
                         hand_image=(pf.hand_image + offset) / frame.scale)  # fmt: skip
        wrong = view.check(pf.body_image, frame.time_s) if view else ""
        if wrong:
            pf = PoseFrame.empty(wrong)
        out.append((frame.time_s, pf))
        if frame.index % preview_every == preview_every // 2:
            previews.append((frame.index, _preview_copy(frame.rgb)))
        if progress and frame.index % 11 == 0:
            progress("pose", min(frame.index / total, 0.999))
    if progress:
        progress("pose", 1.0)
    seq = PoseSequence.stack(out, hand, params.backend, (info.width, info.height))
    return bridge_hand_gaps(seq, params.max_hand_gap_frames), previews, str(est.version)


def analyze(
    path: str | Path,
    hand: Hand,
    params: AnalysisParams | None = None,
    calibration: Calibration | None = None,
    progress: Progress | None = None,
    info: video.MediaInfo | None = None,
) -> Analysis:
    """Analyse one recording of the tested ``hand`` (stages 3-4; no files written).

    Args:
        path: the video file.
        hand: "left" or "right", the hand doing the test.
        params: stage parameters.
        calibration: camera pitch/roll; ``None`` = uncalibrated (pitch 0, flagged).
        progress: called as ``progress(stage, fraction)``.
        info: ``video.probe(path, params.video)``, when the caller has probed already.

    Raises:
        VideoError subclasses for bad files; NoPersonError when nobody is ever found;
        PoseError when the tested hand is never tracked.
    """
    params = params or AnalysisParams()
    calibration = calibration or Calibration(pitch_deg=None)
    if progress:
        progress("video", 0.0)
    info = info or video.probe(path, params.video)
    decoding = decode.DecodeReport()
    found = None
    if params.people:
        found = find_people(
            path, info, params.video, params.model_max_side, params.people_samples,
            calibration, params.person, params.person_at,
        )  # fmt: skip
    view = patient_view(found, (info.width, info.height)) if found else None
    pose, previews, version = estimate_poses(path, info, hand, params, progress, decoding, view)
    damage = decode.integrity_warnings(info, decoding)
    if len(pose) == 0:
        raise PoseError("No frames could be analysed in this video.")
    if len(pose) < params.video.min_duration_s * params.video.fps:
        # The container stated no (or a wrong) duration; the decoded frames decide.
        try:
            video.check_duration(len(pose) / params.video.fps, params.video)
        except VideoTooShortError as exc:
            ends_early = [w for w in damage if w.startswith(decode.ENDS_EARLY)]
            if ends_early:  # say why it is short: the file is cut off
                raise VideoTooShortError(f"{exc.reason} {ends_early[0]}") from None
            raise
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
        warnings=damage
        + collect_warnings(pose, angles, calibration, found)
        + [w for w in (frame_rate_warning(info, params.video),) if w],
        backend_version=version,
        decoding=decoding,
        people=found,
    )
