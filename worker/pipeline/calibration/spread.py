"""Frame-to-frame pitch spread: the box fitted to single frames, for borderline box estimates.

The voted mask gives one fit; whether that fit is pinned down by the scene or by chance shows in
how far fits to the single frames' own masks (hands in other places, other shadows) agree. It
costs one box fit per frame, so it runs only for estimates in the borderline confidence band
(``automatic.SPREAD_BAND``) and on at most ``SPREAD_FRAMES`` of the kept frames; it stops as
soon as the frames fitted so far differ by more than the limit (the verdict is then known).
"""

from __future__ import annotations

import cv2
import numpy as np

from worker.pipeline.calibration.automatic import BOX_MAX_SPREAD_DEG
from worker.pipeline.calibration.boxfit import BoxFitParams, fit_box
from worker.pipeline.errors import CalibrationError

SPREAD_FRAMES = 4  # the spread was measured with 4 frames (bench/bench_calibration_trust.py)
# The voted mask's fit settings, without the pitch profile: the pose does not depend on it
# (it is measured after the fit), and it costs a tenth of the fit. Every scouting search runs
# to the end, from the default starts, as when BOX_MAX_SPREAD_DEG was chosen: a single frame's
# fit settles in whichever dip its starts lead to, so pruning the scouts
# (``BoxFitParams.scout_keep``), or starting from the voted fit's pose (which pulls the frames
# together), changes the spread and the verdicts.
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


def fit_order(frames: list[int]) -> list[int]:
    """The frames in the order they are fitted: the first and the last, then the rest.

    The frames furthest apart in time differ most when the box or the camera drifted, so a
    spread over the limit shows after two fits (``frame_pitch_spread`` then stops).

    Example:
        >>> fit_order([0, 2, 4, 5])
        [0, 5, 2, 4]
    """
    if len(frames) <= 2:
        return list(frames)
    return [frames[0], frames[-1], *frames[1:-1]]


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
    masks: list[np.ndarray],
    kept: np.ndarray,
    size: tuple[int, int],
    n: int = SPREAD_FRAMES,
    *,
    stop_above_deg: float | None = BOX_MAX_SPREAD_DEG,
) -> tuple[float, list[float]]:
    """Spread (max − min, degrees) of the pitches fitted to single kept frames.

    Args:
        masks: the frames' (h, w) uint8 3-class masks at the working resolution.
        kept: (T,) bool, frames that passed the mask filter.
        size: (W, H) of the frames; each mask is fitted at this size, as the voted one is.
        n: at most this many frames are fitted.
        stop_above_deg: stop fitting once the pitches so far spread wider than this (more
            frames can only widen it, so the verdict against this limit is already that of all
            ``n``); None fits all ``n``.

    Returns:
        (spread in degrees, the per-frame pitches in fitting order, ``fit_order``); spread is
        infinite when fewer than two frames gave a pitch. After an early stop the spread is
        that of the frames fitted so far: above ``stop_above_deg``, at most the full spread.
    """
    if len(masks) != len(kept):
        raise ValueError(f"{len(masks)} masks but {len(kept)} kept flags")
    pitches: list[float] = []
    for i in fit_order(spread_frames(kept, n)):
        full = cv2.resize(masks[i], size, interpolation=cv2.INTER_NEAREST)
        p = frame_pitch(full)
        if p is not None:
            pitches.append(round(p, 3))
        if stop_above_deg is not None and len(pitches) >= 2 and np.ptp(pitches) > stop_above_deg:
            break
    spread = float(np.ptp(pitches)) if len(pitches) >= 2 else float("inf")
    return spread, pitches
