"""Slow movement: a lower cutoff where the 2D says it loses nothing (issue 14, ``filtering``),
and where the 2D finger is still at all (``still_frames``).

The 6 Hz low-pass keeps a 0.2 s finger closure's peak speed, and so passes the depth noise in
the 3-6 Hz band wherever the finger is not still in 2D: on a slow flexion (30° in 2-4 s) that
noise makes up most of the fastest 5-frame change and inflates the range's extremes.

The image keypoints are much steadier than the depth, and they move with the same timing as
the 3D. ``kept`` asks them, frame by frame, how much a lower cutoff would lose: the 2D (the
finger relative to the wrist, or the body) low-passed at it and at 6 Hz differ, over a window
around the frame, by at most a small share of the 2D's own movement over that window (or by
less than the 2D jitter): there the movement has nothing above that cutoff, and the 3D can be
filtered at it too. A share, not pixels: a finger curling toward the camera moves little in
2D, and its 2D and 3D lose the same share. ``finger_gates`` and ``body_gates`` give each lower
cutoff's per-frame weight (``eased``); ``filtering.smooth`` blends the zero-phase outputs
(a blend of zero-phase outputs is still zero phase). Near a fast movement the window sees it
and 6 Hz stays.

The still stretches' 0.5 Hz is judged the same way (``finger_gates``), but only against many
times the jitter: the stillness test lets a slow movement through when the 2D shows it by
less than its pixel floor, and where the 2D is clean enough to tell, the stretch is trimmed.
On the real resting clips the still low-pass bends the 2D by up to ~10 × its jitter estimate
(the jitter is not white), so there nothing changes.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np
from scipy.ndimage import maximum_filter1d, uniform_filter1d

from worker.pipeline.filtering_core import interpolate, lowpass, segments
from worker.pipeline.filtering_modes import runs, still_lowpass

if TYPE_CHECKING:
    from worker.pipeline.filtering import FilterParams


def jitter_px(rel: np.ndarray) -> float:
    """Robust SD (px) of white 2D jitter in ``rel`` (T, J, 2), from its second differences
    (white jitter σ gives second differences of SD σ√6)."""
    d2 = rel[2:] - 2 * rel[1:-1] + rel[:-2]
    d2 = d2[np.isfinite(d2)]
    if not d2.size:
        return 0.0
    return 1.4826 * float(np.median(np.abs(d2 - np.median(d2)))) / np.sqrt(6)


def still_frames(
    image: np.ndarray,
    joints: tuple[int, ...],
    window: int,
    tol: float,
    drift_tol: float,
    drift_px: float,
) -> np.ndarray:
    """(T,) bool: the 2D finger is static around this frame.

    Args:
        image: (T, 21, 2) px hand keypoints (NaN where absent).
        joints: the finger's joint indices; positions are taken relative to the wrist.
        window: frames per judgement (odd).
        tol: allowed SD of each joint over the window, a fraction of the palm length (wrist to
            middle MCP); drift_tol: allowed drift (mean of the window's last third minus mean
            of its first third), same unit: steady movement drifts before its SD grows;
            drift_px: but never less than this many pixels: a small hand's 2D wanders by a
            larger share of its size, a large hand's 2D resolves slow movement finely; nor
            less than 4× the drift the recording's own 2D jitter gives (σ from second
            differences of the positions, white jitter σ giving σ√6): a movement smaller than
            the 2D noise cannot be seen in 2D anyway.

    Judged on the window centred on each frame, not "any window holding it": a window that only
    grazes a fast movement has a small SD, and would call the movement still.
    """
    T = len(image)
    out = np.zeros(T, dtype=bool)
    if window > T:
        return out
    rel = image[:, list(joints)] - image[:, :1]  # (T, J, 2)
    palm = np.linalg.norm(image[:, 9] - image[:, 0], axis=-1)
    win = np.lib.stride_tricks.sliding_window_view(rel, window, axis=0)  # (T-w+1, J, 2, w)
    sd = np.sqrt(win.var(axis=-1).sum(axis=-1)).max(axis=-1)  # (T-w+1,) px
    third = max(1, window // 3)
    drift = win[..., -third:].mean(-1) - win[..., :third].mean(-1)  # (T-w+1, J, 2)
    moved = np.linalg.norm(drift, axis=-1).max(axis=-1)  # px
    size = np.median(np.lib.stride_tricks.sliding_window_view(palm, window), axis=-1)
    half = window // 2
    jitter = jitter_px(rel)
    noise_drift = 4.0 * jitter * np.sqrt(2.0 / third) * np.sqrt(2.0)  # the norm of 2 axes
    noise_sd = 4.0 * jitter * np.sqrt(2.0)
    calm = (sd <= np.maximum(tol * size, noise_sd)) & (
        moved <= np.maximum(drift_tol * size, max(drift_px, noise_drift))
    )
    out[half : T - half] = calm & (size > 0)  # NaN anywhere in a window compares False
    # The first and last half window of a tracked stretch lie in its first and last window.
    for a, b in segments(np.isfinite(rel).all(axis=(1, 2)), 0):
        if b - a >= window:
            out[a : a + half], out[b - half : b] = out[a + half], out[b - half - 1]
    return out


def kept(
    fast: np.ndarray, other: np.ndarray, window: int, rel: float, floor_px: float
) -> np.ndarray:
    """(T,) bool: frames where ``other`` loses nothing the 2D can see against ``fast``.

    Args:
        fast, other: (T, J, 2) px, one tracked stretch of the finger's 2D keypoints (relative
            to the wrist) low-passed at the fast cutoff and at a lower one (no NaN).
        window: frames (odd) over which the loss and the movement are compared.
        rel: kept where the largest 2D loss (``other`` - ``fast``) over the window is at most
            this fraction of the 2D movement (largest joint range) over the window ...
        floor_px: ... or at most this many pixels (the 2D jitter: below it nothing is seen).
    """
    loss = maximum_filter1d(np.linalg.norm(other - fast, axis=-1).max(axis=-1), window,
                            mode="nearest")  # fmt: skip
    hi = maximum_filter1d(fast, window, axis=0, mode="nearest")
    lo = -maximum_filter1d(-fast, window, axis=0, mode="nearest")
    moved = np.linalg.norm(hi - lo, axis=-1).max(axis=-1)  # (T,) px
    # A 2D that does not move at all (a backend without it: zeros) is no evidence of slowness.
    return np.asarray(((loss <= rel * moved) & (moved > 0)) | ((loss <= floor_px) & (floor_px > 0)))


def eased(ok: np.ndarray, window: int) -> np.ndarray:
    """(T,) weight in [0, 1] from (T,) bool ``ok``: 1 inside its runs, eased linearly over
    ``window`` frames at their ends, 0 outside (shrunk first: the ramps stay inside)."""
    if len(ok) < window:
        return np.zeros(len(ok))
    core = -maximum_filter1d(-ok.astype(float), window, mode="nearest")
    return np.asarray(uniform_filter1d(core, window, mode="nearest"))


Gates = list[tuple[float, np.ndarray]]  # (cutoff Hz, (T,) weight), applied in this order


def _ladder(
    seg: np.ndarray,
    fast: np.ndarray,
    fs: float,
    cutoffs: tuple[float, ...],
    p: FilterParams,
    floor: float,
) -> np.ndarray:
    """(len(cutoffs), n) weights of each lower cutoff on one tracked stretch: ``seg`` (n, J·2)
    px, ``fast`` (n, J, 2) it at ``p.cutoff_hz``; each ``kept`` (``eased``) on its own."""
    out = np.zeros((len(cutoffs), len(seg)))
    for k, hz in enumerate(cutoffs):
        low = lowpass(seg, fs, hz, p.order).reshape(fast.shape)
        out[k] = eased(kept(fast, low, p.slow_window, p.slow_rel, floor), p.slow_window)
    return out


def finger_gates(
    image: np.ndarray,
    joints: tuple[int, ...],
    ok: np.ndarray,
    still: np.ndarray,
    fs: float,
    p: FilterParams,
) -> tuple[np.ndarray, Gates]:
    """One finger's gates from its 2D, over the tracks of ``ok`` that ``filtering.smooth`` runs.

    Args:
        image: (T, 21, 2) px; joints: the finger's joint indices; ok: (T,) bool frames used;
        still: (T,) bool, the finger's still frames (``still_frames``); fs: Hz.

    Returns:
        still (T,) bool less the frames whose 2D its still low-pass would bend by more than
        ``p.still_trim`` × the 2D jitter (a slow movement the stillness test let through, seen
        only where the 2D is much steadier than that: the stretch is trimmed and low-passed
        anew), and the weights of ``p.slow_cutoff_hz`` then ``p.slower_cutoff_hz``.
    """
    rel = image[:, list(joints)] - image[:, :1]
    cutoffs = tuple(c for c in (p.slow_cutoff_hz, p.slower_cutoff_hz) if c > 0)
    still, weights = still.copy(), np.zeros((len(cutoffs), len(image)))
    ok = ok & np.isfinite(rel).all(axis=(1, 2))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # no frame tracked: NaN palm
        palm = float(np.nanmedian(np.linalg.norm(image[ok, 9] - image[ok, 0], axis=-1)))
    jitter = jitter_px(rel)
    floor = max(p.slow_jitter * jitter, p.slow_floor * palm)
    trim_floor = max(p.still_trim * jitter, p.slow_floor * palm)
    for a, b in segments(ok, p.max_gap):
        seg = interpolate(np.where(ok[a:b, None], rel[a:b].reshape(b - a, -1), np.nan))
        fast = lowpass(seg, fs, p.cutoff_hz, p.order).reshape(b - a, -1, 2)
        for _ in range(3):
            flat = fast.copy()
            for s, e in runs(still[a:b]):
                if e - s >= p.still_window:
                    flat[s:e] = still_lowpass(seg[s:e], fs, p.still_cutoff_hz, s == 0, e == b - a,
                                              p.still_window).reshape(e - s, -1, 2)  # fmt: skip
            keep = kept(fast, flat, p.still_window, p.slow_rel, trim_floor)
            if (keep | ~still[a:b]).all():
                break
            still[a:b] &= keep
        weights[:, a:b] = _ladder(seg, fast, fs, cutoffs, p, floor)
    return still, list(zip(cutoffs, weights, strict=True))


def body_gates(image: np.ndarray, ok: np.ndarray, fs: float, p: FilterParams) -> Gates:
    """The body keypoints' weights of ``p.body_cutoff_hz`` then ``p.body_slower_hz``, from
    their 2D, image (T, 8, 2) px, over the tracks of ok (T,) bool (``kept``, ``eased``)."""
    cutoffs = tuple(c for c in (p.body_cutoff_hz, p.body_slower_hz) if c > 0)
    weights = np.zeros((len(cutoffs), len(image)))
    ok = ok & np.isfinite(image).all(axis=(1, 2))
    floor = p.slow_jitter * jitter_px(image)
    for a, b in segments(ok, p.max_gap):
        seg = interpolate(np.where(ok[a:b, None], image[a:b].reshape(b - a, -1), np.nan))
        fast = lowpass(seg, fs, p.cutoff_hz, p.order).reshape(b - a, -1, 2)
        weights[:, a:b] = _ladder(seg, fast, fs, cutoffs, p, floor)
    return list(zip(cutoffs, weights, strict=True))
