"""Frame-to-frame pitch spread: the box fitted to single frames, for borderline box estimates.

The voted mask gives one fit; whether that fit is pinned down by the scene or by chance shows in
how far fits to the single frames' own masks (hands in other places, other shadows) agree. It
costs one box fit per frame, so it runs only for estimates in the borderline confidence band
(``automatic.SPREAD_BAND``) and on at most ``SPREAD_FRAMES`` of the kept frames.
"""

from __future__ import annotations

import cv2
import numpy as np

from worker.pipeline.calibration.boxfit import BoxFitParams, fit_box
from worker.pipeline.errors import CalibrationError

SPREAD_FRAMES = 4  # the spread was measured with 4 frames (bench/bench_calibration_trust.py)
# The voted mask's fit settings, without the pitch profile: the pose does not depend on it
# (it is measured after the fit), and it costs a tenth of the fit. Every scouting search runs
# to the end, as when BOX_MAX_SPREAD_DEG was chosen: pruning the scouts early
# (``BoxFitParams.scout_keep``) lets single frames settle in other dips.
SPREAD_FIT = BoxFitParams(profile_iter=0, scout_first_iter=BoxFitParams().scout_iter)


def spread_frames(kept: np.ndarray, n: int = SPREAD_FRAMES) -> list[int]:
    """Indices of at most ``n`` kept frames, evenly spread over them.

    Args:
        kept: (T,) bool, the frames that passed the mask filter.
        n: how many at most.
    """
    idx = np.flatnonzero(np.asarray(kept, bool))
    if idx.size <= n:
        return [int(i) for i in idx]
    return [int(idx[round(k)]) for k in np.linspace(0, idx.size - 1, n)]


def frame_pitch(mask: np.ndarray, params: BoxFitParams = SPREAD_FIT) -> float | None:
    """Pitch (degrees, positive down) of the box fitted to one frame's own 3-class mask.

    The fitted model's front face is vertical, so the point map's pitch (front-face normals,
    roll removed) is the fitted pose's own pitch: no ray-cast is needed.

    Args:
        mask: (H, W) uint8 3-class mask at the frame's size.
        params: box fit settings.

    Returns:
        The pitch, or None when this frame's mask is too small to fit.
    """
    try:
        return float(fit_box(mask > 0, params).pose.pitch_deg)
    except CalibrationError:
        return None


def frame_pitch_spread(
    masks: list[np.ndarray], kept: np.ndarray, size: tuple[int, int], n: int = SPREAD_FRAMES
) -> tuple[float, list[float]]:
    """Spread (max − min, degrees) of the pitches fitted to single kept frames.

    Args:
        masks: the frames' (h, w) uint8 3-class masks at the working resolution.
        kept: (T,) bool, frames that passed the mask filter.
        size: (W, H) of the frames; each mask is fitted at this size, as the voted one is.
        n: at most this many frames are fitted.

    Returns:
        (spread in degrees, the per-frame pitches); spread is infinite when fewer than two
        frames gave a pitch.
    """
    pitches = []
    for i in spread_frames(kept, n):
        full = cv2.resize(masks[i], size, interpolation=cv2.INTER_NEAREST)
        p = frame_pitch(full)
        if p is not None:
            pitches.append(round(p, 3))
    spread = float(np.ptp(pitches)) if len(pitches) >= 2 else float("inf")
    return spread, pitches
