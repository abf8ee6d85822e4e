"""Hand-fit consistency from the hand's own 2D scale (issue 14, part of ``filtering``).

MediaPipe sometimes holds a wrong fit of the whole hand: at a track's start for ~20 frames
(a still hand's palm 111 px long instead of 64, its wrist 58 px off, then sliding to the right
fit), or alternating between two fits every other frame. Every finger angle of such a frame is
wrong.

A hand's 2D palm lengths (wrist -> middle MCP and index MCP -> little MCP, px) change as the
hand moves toward or away from the camera or turns, and then smoothly. ``fit_doubts`` marks a
run of frames whose palm lengths depart from the track's robust level (a running median over
``window`` frames) **and** that is entered and left by a jump (or by the track's own start and
end) **while** the hand's wrist, each fit judged on its own, stayed put: during the run, just
before and just after it, and (in mid-track) back where it was after it. A smooth approach
never jumps; a quick turn of a moving hand moves the wrist around it: neither is marked. A
wrong fit starting in a track's first frames takes them along. The frames kept are those
matching the level (about 2 s: mostly the fit the track held longest).

Thresholds: no mark on the tuned real clips nor on 45 synthetic recordings (healthy and
impaired, quick hand turns included); the wrong fits it marks were seen on held-out clips.
"""

from __future__ import annotations

import warnings

import numpy as np

from worker.pipeline.filtering_modes import runs

# A wrong fit starting within this many frames of its track's start takes those frames along.
_FIRST = 2
# A wrong fit in mid-track comes back: the wrist after it within this many palm sizes of before.
_BACK = 0.25
# Frames on each side of a departing run whose wrist must be still too.
_SIDE = 3


def _running_median(x: np.ndarray, window: int) -> np.ndarray:
    """(T, D) running median of ``x`` (T, D) over ``window`` frames, centred, shifted inside
    the series at its ends (a clipped window at a track's start would be half wrong fit)."""
    half, n = window // 2, len(x)
    out = np.empty_like(x)
    for t in range(n):
        lo = max(0, min(t - half, n - window))
        out[t] = np.median(x[lo : lo + window], axis=0)
    return out


def _speed(pos: np.ndarray, frames: np.ndarray, least: bool = False) -> float:
    """Median (or ``least``) px/frame speed of ``pos`` (n, 2) seen at ``frames`` (n,),
    increasing; NaN for fewer than 2 frames."""
    if len(frames) < 2:
        return np.nan
    v = np.linalg.norm(np.diff(pos, axis=0), axis=-1) / np.diff(frames)
    return float(v.min() if least else np.median(v))


def fit_doubts(
    image: np.ndarray,
    ok: np.ndarray,
    window: int,
    tol: float,
    jump: float,
    still: float,
) -> np.ndarray:
    """(T,) bool: frames whose whole-hand 2D fit is inconsistent with the track (wrong fit).

    Args:
        image: (T, 21, 2) px hand keypoints; ok: (T,) bool, frames tracked (runs = tracks).
        window: frames of the running median giving the track's level of each palm length.
        tol: a run departs when a palm length differs from its level by more than ``0.6 tol``
            palm sizes throughout and by more than ``tol`` somewhere (palm size = the larger
            level: a hand turning edge-on shortens one length to a few noisy pixels);
        jump: ... and begins and ends with a frame-to-frame change of a palm length of at
            least this many palm sizes, or at the track's start/end;
        still: ... and the hand's 2D wrist moves at most this many palm sizes per frame
            meanwhile: the median over the departing frames nearby (one other fit), and the
            least over the ``_SIDE`` frames each side, each fit apart (two alternating fits
            each stay put while the hand does); in mid-track it also ends within ``_BACK``
            palm sizes of where it was before the run.
    """
    T = len(image)
    out = np.zeros(T, dtype=bool)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        lengths = np.stack([np.linalg.norm(image[:, 9] - image[:, 0], axis=-1),
                            np.linalg.norm(image[:, 5] - image[:, 17], axis=-1)], 1)  # fmt: skip
        good = ok & np.isfinite(lengths).all(1) & (lengths > 0).all(1)
        good &= np.isfinite(image[:, 0]).all(1)
        for a, b in runs(good):
            if b - a < 3:
                continue
            seg = lengths[a:b]
            level = _running_median(seg, window)
            size = level.max(axis=1)[:, None]  # (n, 1) px
            # In palm sizes, not logs: an edge-on palm's 5 px width doubles without meaning.
            dev = (np.abs(seg - level) / size).max(axis=1)
            steps = np.r_[np.inf, (np.abs(np.diff(seg, axis=0)) / size[1:]).max(axis=1), np.inf]
            size = size[:, 0]
            # Hysteresis: a run departs by over 0.6 tol throughout and by over tol somewhere.
            for s, e in runs(dev > 0.6 * tol):
                if not (dev[s:e] > tol).any() or steps[s] < jump or steps[e] < jump:
                    continue  # small, or entered or left smoothly: real
                back = s > _FIRST and e < b - a  # in mid-track: it came back to where it was
                if back and np.linalg.norm(image[a + e, 0] - image[a + s - 1, 0]) > _BACK * size[s]:
                    continue  # the hand moved somewhere else meanwhile: a real movement
                # A hand that stops after a quick turn was moving just before: sides count.
                lo, hi = max(0, s - _SIDE), min(b - a, e + _SIDE)
                near = np.arange(lo, hi)
                away = dev[lo:hi] > 0.6 * tol
                sides = [(near < s) & c for c in (away, ~away)] + [
                    (near >= e) & c for c in (away, ~away)
                ]
                speeds = [_speed(image[a + near[away], 0], near[away])]
                # A side's least speed: one frame of a third fit there is not a movement.
                speeds += [_speed(image[a + near[m], 0], near[m], least=True) for m in sides]
                known = [v for v in speeds if np.isfinite(v)]
                if known and max(known) <= still * float(np.median(size[s:e])):
                    # Frames before a wrong fit at a track's start are the palm detector's
                    # rough first fit (``filtering_checks.settling``): no better.
                    out[a + (0 if s <= _FIRST else s) : a + e] = True
    return out
