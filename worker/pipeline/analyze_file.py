"""Analyse one recording file into an analysis folder: the one entry point the CLI and the
worker share.

    probe -> calibration (given | saved camera setup | phone gravity | automatic) -> its frame
    -> pose -> kinematics -> artifacts, written to a private folder and swapped in whole

Only a trusted calibration is applied (``camera.applies``). An untrusted estimate, or a
calibration that fails, never loses the recording: it is analysed uncalibrated (camera frame,
flagged) and summary.json's calibration block says why (``trusted``, ``applied``, ``reason``;
the withheld estimate under ``estimate``). An ImportError is not a calibration failure (a broken
install must show), so it propagates.
"""

from __future__ import annotations

import logging
import os
import shutil
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from worker.pipeline import artifacts, faces, people_files, video
from worker.pipeline.analysis import Analysis, AnalysisParams, Progress, analyze
from worker.pipeline.camera import Calibration, applies, withheld
from worker.pipeline.errors import CalibrationError
from worker.pipeline.pose.base import Hand

if TYPE_CHECKING:
    from worker.pipeline.calibration.setups import SavedSetup

log = logging.getLogger(__name__)


def calibrate(
    path: Path, info: video.MediaInfo | None = None, setup: SavedSetup | None = None
) -> Calibration:
    """The calibration stage: a saved camera setup when given, else the phone's gravity when the
    recording carries it (``device``), else the automatic methods.

    ``path`` is a video (``info`` its probe; probed when None) or a still image.

    A setup that does not fit this recording (another frame shape) or is not trusted falls back
    to the next source; when every source fails the result is uncalibrated, with the reason in
    its details. The result may be untrusted: ``analyze_file`` then withholds it.
    """
    from worker.pipeline.calibration import calibrate_automatically, calibrate_video
    from worker.pipeline.calibration.device import device_calibration

    if setup is not None:
        try:
            cal = calibrate_video(path, info, "setup", setup=setup)
            if cal.trusted:
                return cal
            log.warning("camera setup not trusted; calibrating automatically")
        except CalibrationError as exc:
            log.warning("camera setup not applicable (%s); calibrating automatically", exc.code)
    phone = None
    try:
        phone = device_calibration(path)
    except CalibrationError as exc:
        log.warning("phone gravity unusable (%s); calibrating automatically", exc.code)
    if phone is not None and phone.trusted:
        return phone
    try:
        auto = calibrate_automatically(path, info)
        return auto if auto.trusted or phone is None else phone
    except CalibrationError as exc:
        if phone is not None:
            return phone
        reason = f"Not applied: {exc.reason}"
        return Calibration(pitch_deg=None, details={"auto_error": exc.reason, "reason": reason})
    except (ImportError, MemoryError):
        raise
    except Exception as exc:  # a calibration bug must not lose the recording: flagged instead
        log.exception("calibration failed on an internal error")
        reason = f"The automatic calibration stopped on an internal error ({type(exc).__name__})."
        return Calibration(
            pitch_deg=None, details={"auto_error": reason, "reason": f"Not applied: {reason}"}
        )


def calibration_frame(path: Path, info: video.MediaInfo, cal: Calibration) -> np.ndarray | None:
    """The frame (H, W, 3) RGB uint8 the calibration looked at (its best frame; else the first),
    or None when it cannot be read."""
    from worker.pipeline.calibration import read_frame

    index = int(cal.details.get("best_frame", 0) or 0)
    try:
        return read_frame(path, info, index)[0][1]
    except Exception as exc:  # the frame is a convenience for the page, never a failure
        log.warning("calibration frame %d unreadable (%s)", index, type(exc).__name__)
        return None


def analyze_file(
    path: str | Path,
    hand: Hand,
    out_dir: str | Path,
    params: AnalysisParams | None = None,
    *,
    given: Calibration | None = None,
    setup: SavedSetup | None = None,
    progress: Progress | None = None,
) -> Analysis:
    """Analyse the recording at ``path`` of the tested ``hand`` and write ``out_dir``.

    Args:
        path: the video file.
        hand: "left" or "right".
        out_dir: the analysis folder; replaced whole, and only once everything is written
            (a run that fails leaves an earlier folder as it was, and no partial one).
        params: stage parameters (defaults when None).
        given: a calibration the user stated (e.g. ``--pitch``); skips calibrating, trusted.
        setup: a saved camera setup to use before the automatic calibration.
        progress: called as ``progress(stage, fraction)``; stages "calibration", "pose",
            "kinematics".

    Raises:
        PipelineError subclasses (bad video, nobody in view, hand never tracked).
    """
    path, out = Path(path), Path(out_dir)
    params = params or AnalysisParams()
    info = video.probe(path, params.video)
    if progress:
        progress("calibration", 0.0)
    # A calibration the caller states (``--pitch``) is a person's word: trusted as given.
    found = (
        replace(given, trusted=given.pitch_deg is not None)
        if given is not None
        else calibrate(path, info, setup)
    )
    cal = found if applies(found) else withheld(found)  # an untrusted estimate is never applied
    frame = calibration_frame(path, info, cal)
    result = analyze(path, hand, params, cal, progress, info=info)
    work = artifacts.work_dir(out)
    shutil.rmtree(work, ignore_errors=True)
    try:
        artifacts.write_analysis(result, work, faces_params=params.faces)
        if result.people is not None:  # people.json, the people frame, summary's "people"
            people_files.write_people(result.people, work, params.faces)
        if frame is not None:
            artifacts.write_calibration_frame(frame, work, params.faces, _heads(result, cal))
        if out.exists():
            shutil.rmtree(out)
        os.replace(work, out)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return result


def _heads(result: Analysis, cal: Calibration) -> list[faces.Box]:
    """Head boxes on the calibration frame: the patient's (from the pose of that frame) and
    everyone's found by the people stage (where each was seen nearest the representative
    frame; people sit still at a BBT), in recording pixels."""
    i = int(cal.details.get("best_frame", 0) or 0)
    heads = [faces.head_box(result.pose.body_image[i])] if 0 <= i < len(result.pose) else []
    if result.people is not None:
        found = (result.people.on_frame(k) for k in range(len(result.people.tracks)))
        heads += [p.head for p in found if p is not None]
    return [h for h in heads if h is not None]
