"""The automatic calibration policy: what runs when nobody chose a method, and how far to trust it.

A recording nobody calibrated by hand gets the box method (``auto``) and, when no box is found,
the printed marker (``marker``): ``AUTOMATIC_METHODS``, in that order. Every method scores its
result in [0, 1] with the rules below; a result under ``camera.LOW_CONFIDENCE`` is kept but
flagged (``analysis.calibration_warning``) so that the therapist checks it or clicks the corners.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from worker.pipeline.camera import Calibration
from worker.pipeline.errors import CalibrationError

if TYPE_CHECKING:
    from worker.pipeline.calibration.methods import CalibrationParams
    from worker.pipeline.video import MediaInfo

AUTOMATIC_METHODS = ("auto", "marker")  # the box first; a printed marker if the box is not found


def box_confidence(
    fit_confidence: float, kept_frac: float, cut_by_frame: bool, area_frac: float
) -> float:
    """Confidence of the box method.

    Args:
        fit_confidence: the point-map source's own confidence, [0, 1].
        kept_frac: fraction of the sampled frames that passed the mask filter, [0, 1]; below
            30 % the box was seen consistently too rarely to be sure of it.
        cut_by_frame: the voted box mask touches the image border.
        area_frac: fraction of the image the voted box mask covers, [0, 1].

    Returns:
        Confidence in [0, 1].
    """
    confidence = float(fit_confidence * min(1.0, kept_frac / 0.3))
    if cut_by_frame:
        confidence *= 0.5  # the box runs out of the frame: fewer edges constrain the fit
    if area_frac > 0.6:
        confidence = 0.0  # "box" fills the frame: the table or the wall was taken for it
    return confidence


def marker_confidence(found_frac: float, ambiguity: float, side_px: float) -> float:
    """Confidence of the marker method.

    Confident when the marker is seen often, big enough in the image and its planar pose is
    unambiguous. A marker a few tens of pixels wide still gives the pitch (±1°) but hardly the
    roll: its perspective distortion, which the roll rests on, is below a pixel.

    Args:
        found_frac: fraction of the searched frames the marker was found in, [0, 1].
        ambiguity: best / second-best PnP reprojection error, [0, 1] (near 1 = ambiguous).
        side_px: the marker's mean side length in the image, pixels.

    Returns:
        Confidence in [0, 1].
    """
    return (min(1.0, found_frac / 0.2) * float(np.clip((1.0 - ambiguity) / 0.5, 0.2, 1.0))
            * min(1.0, side_px / 60.0))  # fmt: skip


def corners_confidence(focal_source: str) -> float:
    """Confidence of clicked corners: full, unless the focal length was only a prior guess."""
    return 1.0 if focal_source != "prior" else 0.7


def calibrate_automatically(
    path: str | Path, info: MediaInfo | None = None, params: CalibrationParams | None = None
) -> Calibration:
    """The calibration a recording gets when nobody chose one: each of AUTOMATIC_METHODS in
    turn, the first that succeeds (a low-confidence result is returned, and flagged later).

    Args:
        path: a recording or a still image.
        info: its ``video.probe`` result; probed when None.
        params: backends, thresholds and sampling.

    Raises:
        CalibrationError: with the box method's reason, when every method fails.
    """
    # Through the package's public entry point, so that each try is the ``calibrate_video``
    # that callers see (and may wrap, as the job tests do).
    from worker.pipeline import calibration

    reasons: dict[str, str] = {}
    for method in AUTOMATIC_METHODS:
        try:
            return calibration.calibrate_video(path, info, method, params)
        except CalibrationError as exc:
            reasons[method] = exc.reason
    raise CalibrationError(reasons[AUTOMATIC_METHODS[0]])
