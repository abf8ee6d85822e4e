"""Series helpers of ``worker.pipeline.filtering`` (issue 14): tracked segments, Hampel outlier
rejection, bridging short gaps and the zero-phase Butterworth low-pass."""

from __future__ import annotations

import warnings
from functools import lru_cache

import numpy as np
from scipy.signal import butter, filtfilt


def segments(ok: np.ndarray, max_gap: int) -> list[tuple[int, int]]:
    """[start, stop) runs of ``ok`` frames, gaps of at most ``max_gap`` frames bridged.

    Example: ``segments(np.array([1, 1, 0, 1, 0, 0, 0, 1], bool), 1) == [(0, 4), (7, 8)]``.
    """
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > max_gap + 1)
    starts = np.r_[idx[0], idx[breaks + 1]]
    stops = np.r_[idx[breaks], idx[-1]] + 1
    return [(int(a), int(b)) for a, b in zip(starts, stops, strict=True)]


def hampel(x: np.ndarray, window: int, sigmas: float, dim: int = 3) -> np.ndarray:
    """Replace outlying rows of ``x`` (T, J·dim) by their window's median points.

    Each point (``dim`` consecutive columns) is judged as a whole: an outlier lies further than
    ``sigmas`` robust SDs from its window's median point. A row with an outlying point is
    replaced whole, so a finger's shape is never half replaced (its angles would be garbage).
    The robust SD is the window's own (1.4826 × median distance to the median point), floored
    at the series' median of it: a video that repeats frames makes a window's own ~0.
    NaN rows are ignored and stay NaN.
    """
    T = len(x)
    pts = x.reshape(T, -1, dim)
    half = window // 2
    # Mirrored, not repeated: an edge sample repeated fills its own window, never rejected.
    pad = np.pad(pts, ((half, half), (0, 0), (0, 0)), mode="reflect" if half < T else "edge")
    win = np.lib.stride_tricks.sliding_window_view(pad, window, axis=0)  # (T, J, dim, window)
    median = np.median if np.isfinite(x).all() else np.nanmedian  # the first is ~10× faster
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows
        med = median(win, axis=-1)  # (T, J, dim)
        spread = np.linalg.norm(win - med[..., None], axis=2)  # (T, J, window)
        local = 1.4826 * median(spread, axis=-1)  # (T, J)
        scale = np.maximum(local, np.nanmedian(local, axis=0))
    bad = np.linalg.norm(pts - med, axis=-1) > sigmas * np.maximum(scale, 1e-12)
    bad = bad.any(axis=1)
    out = pts.copy()
    out[bad] = med[bad]
    return out.reshape(x.shape)


def interpolate(x: np.ndarray) -> np.ndarray:
    """Fill NaN rows of ``x`` (T, D) linearly between finite rows (edges held)."""
    ok = np.isfinite(x).all(axis=1)
    if ok.all() or not ok.any():
        return x
    t = np.arange(len(x))
    return np.stack([np.interp(t, t[ok], x[ok, d]) for d in range(x.shape[1])], axis=1)


@lru_cache(maxsize=64)
def butter_ba(order: int, wn: float) -> tuple[np.ndarray, np.ndarray]:
    """Butterworth low-pass (b, a) coefficients, cached: designing one costs more than
    filtering a keypoint series with it. Callers must not modify them."""
    b, a = butter(order, wn)
    return np.asarray(b), np.asarray(a)


def lowpass(x: np.ndarray, fs: float, cutoff_hz: float, order: int) -> np.ndarray:
    """Zero-phase Butterworth low-pass of ``x`` (T, D) sampled at ``fs`` Hz (no NaN allowed).

    Series too short for the filter's padding come back unchanged.
    """
    wn = min(cutoff_hz / (0.5 * fs), 0.99)
    b, a = butter_ba(order, wn)
    padlen = 3 * max(len(a), len(b))
    if len(x) <= padlen:
        if len(x) <= 2 * order:
            return x
        padlen = len(x) - 1
    return np.asarray(filtfilt(b, a, x, axis=0, padlen=padlen))
