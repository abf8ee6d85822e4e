"""Analyse one recording file into an analysis folder: the one entry point the CLI and the
worker share.

    probe -> calibration (given | saved camera setup | automatic) -> its frame -> pose ->
    kinematics -> artifacts, written to a private folder and swapped in whole

A calibration that fails never loses the recording: it is analysed uncalibrated (camera frame,
flagged) and the reason is kept in summary.json's calibration block (``auto_error``). An
ImportError is not a calibration failure (a broken install must show), so it propagates.
"""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from worker.pipeline import artifacts, video
from worker.pipeline.analysis import Analysis, AnalysisParams, Progress, analyze
from worker.pipeline.camera import Calibration
from worker.pipeline.errors import CalibrationError
from worker.pipeline.pose.base import Hand

if TYPE_CHECKING:
    from worker.pipeline.calibration.setups import SavedSetup

log = logging.getLogger(__name__)


def calibrate(
    path: Path, info: video.MediaInfo | None = None, setup: SavedSetup | None = None
) -> Calibration:
    """The calibration stage: a saved camera setup when given, else the automatic method.

    ``path`` is a video (``info`` its probe; probed when None) or a still image.

    A setup that does not fit this recording (another frame shape) falls back to the automatic
    method; when that fails too the result is uncalibrated, with the reason in its details.
    """
    from worker.pipeline.calibration import calibrate_automatically, calibrate_video

    if setup is not None:
        try:
            return calibrate_video(path, info, "setup", setup=setup)
        except CalibrationError as exc:
            log.warning("camera setup not applicable (%s); calibrating automatically", exc.code)
    try:
        return calibrate_automatically(path, info)
    except CalibrationError as exc:
        return Calibration(pitch_deg=None, details={"auto_error": exc.reason})
    except (ImportError, MemoryError):
        raise
    except Exception as exc:  # a calibration bug must not lose the recording: flagged instead
        log.exception("calibration failed on an internal error")
        reason = f"The automatic calibration stopped on an internal error ({type(exc).__name__})."
        return Calibration(pitch_deg=None, details={"auto_error": reason})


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
        given: a calibration the user stated (e.g. ``--pitch``); skips calibrating.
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
    cal = given if given is not None else calibrate(path, info, setup)
    frame = calibration_frame(path, info, cal)
    result = analyze(path, hand, params, cal, progress, info=info)
    work = artifacts.work_dir(out)
    shutil.rmtree(work, ignore_errors=True)
    try:
        artifacts.write_analysis(result, work)
        if frame is not None:
            artifacts.write_calibration_frame(frame, work)
        if out.exists():
            shutil.rmtree(out)
        os.replace(work, out)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return result
