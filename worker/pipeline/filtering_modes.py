"""Depth-mode jumps on a still finger (issue 14, part of ``worker.pipeline.filtering``).

MediaPipe's 3D hand can flip between two depth "modes" while the 2D hand does not move: a
bone's depth sign is ambiguous from one view, so a finger angle jumps (e.g. 70° -> 115°) and
back, for one frame or for dozens. A Hampel window of 7 frames cannot reject a mode that lasts
longer than 3, and a low-pass only averages the two modes.

On each stretch where the finger's 2D is still (``filtering_slow.still_frames``), the finger's 3D
shape should be constant. ``reject_modes`` finds the stretch's dominant 3D shape (the frame
with the most frames near it), and every frame whose 3D shape is far from it while its 2D shape
is not (the image says the finger did not move) is replaced by the dominant shape, interpolated
in time from its nearest dominant frames. A frame whose 2D moved along with its 3D is kept: that
is a real movement, however small the 2D gate judged it.

Also the still stretches' other helpers: ``close_holes`` (1-2 frame 2D glitches do not split a
stretch) and ``still_lowpass`` (their low-pass, not pinned to a noisy first or last sample).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import filtfilt

from worker.pipeline.filtering_core import butter_ba

# At most this many candidate centres per stretch (every k-th frame), so the cost stays
# linear in the stretch length.
_CANDIDATES = 64


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) runs of True in the (T,) bool ``mask``."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def close_holes(mask: np.ndarray, longest: int) -> np.ndarray:
    """(T,) bool ``mask`` with its False runs of at most ``longest`` frames between two True
    runs set True."""
    out = mask.copy()
    for s, e in runs(~mask):
        if s > 0 and e < len(mask) and e - s <= longest:
            out[s:e] = True
    return out


def still_lowpass(
    x: np.ndarray, fs: float, cutoff_hz: float, first: bool, last: bool, window: int
) -> np.ndarray:
    """Zero-phase 2nd-order Butterworth of a still stretch ``x`` (T, D), no NaN.

    filtfilt starts its (slow) filter at the first padded sample. At a join with movement the
    ends are odd-mirrored (the output meets the moving part); at the track's own ends
    (``first``, ``last``) they are padded with the median of the end ``window`` frames instead:
    odd mirroring would start the filter at one noisy sample, and at 0.5 Hz it takes seconds to
    forget it.
    """
    b, a = butter_ba(2, min(cutoff_hz / (0.5 * fs), 0.99))
    n = min(len(x) - 1, 3 * max(len(a), len(b)))
    if n < 1:
        return x
    head = np.repeat(np.median(x[:window], axis=0)[None], n, 0) if first else 2 * x[0] - x[n:0:-1]
    tail = (
        np.repeat(np.median(x[-window:], axis=0)[None], n, 0)
        if last
        else 2 * x[-1] - x[-2 : -n - 2 : -1]
    )
    y = filtfilt(b, a, np.concatenate([head, x, tail]), axis=0, padtype=None)
    return np.asarray(y[n : n + len(x)])


def _shape_distance(x: np.ndarray, ref: np.ndarray, dim: int) -> np.ndarray:
    """(n,) largest joint distance between each row of ``x`` (n, J·dim) and ``ref`` (J·dim,)."""
    d = (x - ref).reshape(len(x), -1, dim)
    return np.asarray(np.linalg.norm(d, axis=-1).max(axis=-1))


def dominant_mode(x: np.ndarray, radius: float) -> np.ndarray:
    """(n,) bool: the frames of ``x`` (n, J·3) in its densest cluster of 3D shapes.

    The centre is the candidate frame with the most frames within ``radius`` (ties: the
    earliest), refined once to the coordinate-wise median of those frames.
    """
    n = len(x)
    pts = x.reshape(n, -1, 3)
    cand = pts[:: max(1, n // _CANDIDATES)]  # (C, J, 3)
    dist = np.linalg.norm(pts[None] - cand[:, None], axis=-1).max(axis=-1)  # (C, n)
    near = dist[int(np.argmax((dist <= radius).sum(axis=1)))] <= radius
    centre = np.median(x[near], axis=0)
    return _shape_distance(x, centre, 3) <= radius


def reject_modes(
    x: np.ndarray,
    image: np.ndarray,
    still: np.ndarray,
    palm3: float,
    palm2: float,
    sigmas: float,
    floor: float,
    ratio: float,
    min_run: int,
) -> np.ndarray:
    """Replace the second-mode frames of a finger's 3D keypoints on its still 2D stretches.

    Args:
        x: (T, J·3) wrist-relative 3D keypoints of one finger, metres (NaN where absent).
        image: (T, J·2) the same joints relative to the wrist in the image, px.
        still: (T,) bool, frames where the finger's 2D is static.
        palm3, palm2: the palm length (wrist to middle MCP) in 3D (m) and in the image (px).
        sigmas: a frame is in another mode when its 3D shape is further than ``sigmas`` ×
            the stretch's median frame-to-frame 3D step from the dominant shape ...
        floor: ... and further than ``floor`` palm lengths (noise-free series, repeated frames);
        ratio: ... while its 2D shape is less than ``ratio`` × that far (both in palm lengths)
            from the dominant frames' median 2D shape: the image did not see the finger move.
        min_run: still stretches shorter than this (frames) are left alone.

    Returns:
        (T, J·3) with those frames replaced; every other frame unchanged.
    """
    out = np.array(x, dtype=float)
    if not (palm3 > 0 and palm2 > 0):
        return out
    for s, e in runs(still):
        idx = np.arange(s, e)[np.isfinite(x[s:e]).all(axis=1) & np.isfinite(image[s:e]).all(1)]
        if len(idx) < min_run:
            continue
        seg, img = x[idx], image[idx]
        step = float(np.median(np.linalg.norm(np.diff(seg, axis=0).reshape(len(seg) - 1, -1, 3),
                                              axis=-1).max(axis=-1)))  # fmt: skip
        radius = max(sigmas * step, floor * palm3)
        main = dominant_mode(seg, radius)
        if main.sum() < max(min_run, len(seg) // 3):  # no clearly dominant shape: leave it
            continue
        d3 = _shape_distance(seg, np.median(seg[main], axis=0), 3) / palm3
        d2 = _shape_distance(img, np.median(img[main], axis=0), 2) / palm2
        jump = ~main & (d2 < ratio * d3)
        if not jump.any():
            continue
        keep = idx[main]
        for c in range(x.shape[1]):
            out[idx[jump], c] = np.interp(idx[jump], keep, x[keep, c])
    return out
