"""Transfer cycles and their phases from the hand's path and grip aperture.

One Box and Block Test cycle: **reach** (from the pause above the start compartment down to
the block), **grasp** (the hand closes on it), **transport** (lift, over the partition),
**release** (the hand opens over the far compartment) and **return** (back to the next pause).
Boundaries (seconds), in order: start, grasp start, grasp end, release start, release end, end.

Grasp and release are found in the grip aperture (``signals.HandTrack.aperture``): a closing
is a fall of at least ``grasp_depth`` of its 5-95 % range from an open peak into a trough,
timed from where it leaves the peak to where it reaches the trough (``edge`` = 10 % of the
change, at each end); an opening likewise. A closing counts as a grasp only at the end of a
reach (``min_reach_m``). Each grasp and the opening after it are one attempt; it is a
completed transport when the hand opened on the far side (``lateral``: at least
``min_transport_m`` and ``transport_share`` of the typical distance further across than where
it closed). When the fingers give no transport (aperture range too small: fingers stay
flexed, the hand model lost the fingers; or no closing carried anything across), the speed
decides: each crossing of the middle of the hand's sideways range is a transport, with the
grasp and release at the nearest clear speed minima before and after it. A cycle starts and
ends at the first clear pause in speed back over the start compartment between one release
and the next grasp.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

PHASES = ("reach", "grasp", "transport", "release", "return")


@dataclass(frozen=True)
class PhaseParams:
    """Thresholds of the phase code (dimensionless unless named).

    Attributes:
        position_hz, aperture_hz: low-pass cut-offs of the palm path and the aperture.
        edge: share of a closing/opening that marks its start and end (10 % / 90 %).
        min_aperture_range: aperture 5-95 % range below which the fingers are not read.
        grasp_depth: a grasp closes the hand by at least this share of its aperture range.
        min_transport_m: a release this much further across than the grasp, at least...
        transport_share: ...and this share of the typical (75th percentile) distance.
        min_motion_m: a hand whose 5-95 % range is smaller than this rested.
        min_reach_m: a grasp ends a reach from at least this far away.
        rest_speed_m_s: slower than this, the hand rests (movement onset / offset).
        max_reach_s: how far before the first grasp (after the last release) a cycle reaches.
        stop_level: speed method: a stop lasts while speed < min + this x (p95 - min).
    """

    position_hz: float = 6.0
    aperture_hz: float = 5.0
    edge: float = 0.1
    min_aperture_range: float = 0.2
    grasp_depth: float = 0.5
    min_transport_m: float = 0.02
    min_motion_m: float = 0.05
    min_reach_m: float = 0.05
    transport_share: float = 0.4
    rest_speed_m_s: float = 0.05
    max_reach_s: float = 2.0
    stop_level: float = 0.2


@dataclass(frozen=True)
class Attempt:
    """One grasp and the release after it, frame indices (inclusive) and times.

    Attributes:
        grasp_s, release_s: (start, end) seconds.
        grasp_i, release_i: (start, end) frame indices bracketing them.
        completed: the block crossed to the far side.
    """

    grasp_s: tuple[float, float]
    release_s: tuple[float, float]
    grasp_i: tuple[int, int]
    release_i: tuple[int, int]
    completed: bool


def _cross(t: np.ndarray, y: np.ndarray, k: int, level: float) -> float:
    """Time where y passes ``level`` between frames k and k+1 (linear)."""
    if k + 1 >= len(y) or y[k + 1] == y[k]:
        return float(t[min(k, len(t) - 1)])
    f = float(np.clip((level - y[k]) / (y[k + 1] - y[k]), 0.0, 1.0))
    return float(t[k] + f * (t[k + 1] - t[k]))


def _walk(y: np.ndarray, k: int, step: int, up: bool) -> int:
    """From frame k, step (+1/-1) while y keeps rising (``up``) or falling: the nearest
    extremum in that direction."""
    sign = 1.0 if up else -1.0
    while 0 <= k + step < len(y) and sign * (y[k + step] - y[k]) >= 0:
        k += step
    return k


def _change(
    t: np.ndarray, a: np.ndarray, i0: int, i1: int, edge: float
) -> tuple[float, float, int, int]:
    """Start and end of a monotone-ish change of ``a`` from frame i0 to i1 (a closing when
    a falls, an opening when it rises): where it leaves the first ``edge`` of the change and
    where it enters the last. Returns (start_s, end_s, start_i, end_i)."""
    sign = 1.0 if a[i1] >= a[i0] else -1.0
    y = sign * a[i0 : i1 + 1]  # rising in y
    size = y[-1] - y[0]
    start_lvl, end_lvl = y[0] + edge * size, y[-1] - edge * size
    ks = int(np.nonzero(y <= start_lvl)[0].max())
    ke = max(int(np.nonzero(y >= end_lvl)[0].min()), ks)
    ys = sign * a
    s = _cross(t, ys, i0 + ks, start_lvl) if ks < len(y) - 1 else float(t[i0 + ks])
    e = _cross(t, ys, i0 + ke - 1, end_lvl) if ke > 0 else float(t[i0])
    return s, max(s, e), i0 + ks, i0 + ke


def grip_events(
    t: np.ndarray, a: np.ndarray, p: PhaseParams
) -> list[tuple[str, float, float, int, int]] | None:
    """Closings and openings of the hand, in time order.

    A closing ends in a trough of the aperture at least ``grasp_depth`` of its 5-95 % range
    deep on both sides (a hand relaxing between blocks closes less); it starts at the highest
    the nearest open peak before it, and the opening after it runs to the nearest open peak
    after it (the highest aperture in between when no peak stands out).

    Args:
        t: (T,) seconds; a: (T,) smoothed aperture; p: thresholds.

    Returns:
        [(kind "close"/"open", start_s, end_s, start_i, end_i)], or None when the aperture
        range is too small to read (or the aperture is missing).
    """
    from scipy.signal import find_peaks

    if len(a) < 5 or not np.isfinite(a).all():
        return None
    lo, hi = np.percentile(a, [5, 95])
    size = p.grasp_depth * float(hi - lo)
    if hi - lo < p.min_aperture_range:
        return None
    troughs = find_peaks(-a, prominence=size)[0]
    peaks = find_peaks(a, prominence=0.25 * size)[0]
    out: list[tuple[str, float, float, int, int]] = []
    for n, q in enumerate(troughs):
        before = troughs[n - 1] if n > 0 else 0
        after = troughs[n + 1] if n + 1 < len(troughs) else len(a) - 1
        # The nearest clear peak high enough on each side (the hand may open, relax and open
        # again between two grasps); the highest point when there is none.
        high = peaks[(a[peaks] - a[q] >= size) & (peaks >= before) & (peaks <= after)]
        left, right = high[high < q], high[high > q]
        top = int(left[-1]) if len(left) else before + int(np.argmax(a[before : q + 1]))
        nxt = int(right[0]) if len(right) else q + int(np.argmax(a[q : after + 1]))
        if a[top] - a[q] >= size:
            s, e, ks, ke = _change(t, a, top, int(q), p.edge)
            out.append(("close", s, e, ks, ke))
            if a[nxt] - a[q] >= size:
                s, e, ks, ke = _change(t, a, int(q), nxt, p.edge)
                out.append(("open", s, e, ks, ke))
    return out


def _reached(position: np.ndarray, t: np.ndarray, end: int, window_s: float) -> float:
    """How far (metres) the hand was, within ``window_s`` before frame ``end``, from where it
    is at ``end``: a grasp comes at the end of a reach."""
    start = int(np.searchsorted(t, t[end] - window_s))
    return float(np.linalg.norm(position[start : end + 1] - position[end], axis=1).max())


def grip_attempts(
    events: list[tuple[str, float, float, int, int]],
    lateral: np.ndarray,
    p: PhaseParams,
    position: np.ndarray | None = None,
    t: np.ndarray | None = None,
) -> list[Attempt]:
    """Pair each closing with the opening after it; mark those that carried the block across.

    Args:
        events: ``grip_events`` output; lateral: (T,) metres, a transport increases it.
        position, t: (T, 3) metres and (T,) seconds; with them a closing counts as a grasp
            only if the hand arrived from at least ``min_reach_m`` away within
            ``max_reach_s`` (a hand resting on the table may read as closed and twitch).
    """
    pairs = [
        (c, o) for c, o in itertools.pairwise(events)
        if c[0] == "close" and o[0] == "open"
    ]  # fmt: skip
    if position is not None and t is not None:
        pairs = [
            (c, o) for c, o in pairs
            if _reached(position, t, c[4], p.max_reach_s) >= p.min_reach_m
        ]  # fmt: skip
    # How far across the hand opened from where it closed: a failed grasp opens where it
    # closed, a transport a compartment further across.
    moved = [float(lateral[o[3] : o[4] + 1].max() - lateral[c[4]]) for c, o in pairs]
    typical = float(np.percentile(moved, 75)) if moved else 0.0
    needed = max(p.min_transport_m, p.transport_share * typical)
    return [
        Attempt((c[1], c[2]), (max(o[1], c[2]), max(o[2], c[2])), (c[3], c[4]),
                (max(o[3], c[4]), max(o[4], c[4])), m >= needed)
        for (c, o), m in zip(pairs, moved, strict=True)
    ]  # fmt: skip


def _stop(v: np.ndarray, i0: int, i1: int, level: float, last: bool) -> tuple[int, int] | None:
    """A stop of the hand in frames [i0, i1]: the last (``last``) or first dip in speed
    between two movements (a faster stretch on both sides, at least half the window's peak),
    else the last/first clear minimum; with the frames around it where the speed stays below
    ``level`` above it: (start_i, end_i), or None. A rest before the first reach is no dip."""
    if i1 - i0 < 2:
        return None
    seg = v[i0 : i1 + 1]
    lo, hi = float(seg.min()), float(seg.max())
    minima = [k for k in range(i0, i1 + 1)
              if (k == i0 or v[k] <= v[k - 1]) and (k == i1 or v[k] <= v[k + 1])]  # fmt: skip
    fast = 0.5 * hi
    dips = [k for k in minima
            if v[i0:k].max(initial=0) >= fast and v[k + 1 : i1 + 1].max(initial=0) >= fast
            and v[k] <= lo + PAUSE_DEPTH * (hi - lo) + 0.25 * (fast - lo)]  # fmt: skip
    ks = dips or [k for k in minima if v[k] <= lo + PAUSE_DEPTH * (hi - lo)]
    k = ks[-1] if last else ks[0]
    thr = v[k] + level
    ks_, ke = k, k
    while ks_ > i0 and v[ks_ - 1] < thr:
        ks_ -= 1
    while ke < i1 and v[ke + 1] < thr:
        ke += 1
    return ks_, ke


def speed_attempts(
    t: np.ndarray, v: np.ndarray, lateral: np.ndarray, p: PhaseParams
) -> list[Attempt]:
    """Transports from sideways crossings when the fingers cannot be read.

    Args:
        t: (T,) s; v: (T,) smoothed speed m/s; lateral: (T,) metres (transport increases it).
    """
    lo, hi = np.percentile(lateral, [10, 90])
    if hi - lo < p.min_transport_m:
        return []
    mid, band = 0.5 * (lo + hi), 0.2 * (hi - lo)
    side = np.where(lateral >= mid + band, 1, np.where(lateral <= mid - band, -1, 0))
    marks = np.nonzero(side)[0]
    changes = [(int(a), int(b)) for a, b in itertools.pairwise(marks) if side[a] != side[b]]
    level = p.stop_level * float(np.percentile(v, 95))
    fps = 1.0 / float(np.median(np.diff(t)))
    out: list[Attempt] = []
    for n, (a, b) in enumerate(changes):
        if side[a] > 0:
            continue  # a return
        before = changes[n - 1][1] if n > 0 else max(0, a - int(p.max_reach_s * fps))
        after = changes[n + 1][0] if n + 1 < len(changes) else len(v) - 1
        cross = a + int(np.argmax(lateral[a : b + 1] >= mid))  # where it passed the middle
        grasp = _stop(v, before, cross, level, last=True)  # just before it crossed
        release = _stop(v, cross, after, level, last=False)  # just after
        if grasp is None or release is None:
            continue
        grasp_s = (float(t[grasp[0]]), float(t[grasp[1]]))
        release_s = (float(t[release[0]]), float(t[release[1]]))
        out.append(Attempt(grasp_s, release_s, grasp, release, True))
    return out


def _pause(v: np.ndarray, i0: int, i1: int, lateral: np.ndarray | None = None) -> int | None:
    """Where the hand paused between frames i0 and i1 (exclusive), or None: the first clear
    local minimum of speed (within ``PAUSE_DEPTH`` of the window's slowest) back on the near
    side (``lateral`` below the midpoint of frames i0 and i1). A patient may hesitate over the
    far compartment after letting go, or in the start compartment before grasping: the cycle
    starts at the first pause back over the start compartment."""
    ks = [k for k in range(i0 + 1, i1) if v[k] <= v[k - 1] and v[k] <= v[k + 1]]
    if not ks:
        return None
    lo, hi = float(v[i0 : i1 + 1].min()), float(v[i0 : i1 + 1].max())
    ks = [k for k in ks if v[k] <= lo + PAUSE_DEPTH * (hi - lo)] or ks
    if lateral is not None:
        mid = 0.5 * (lateral[i0] + lateral[i1])
        ks = [k for k in ks if lateral[k] <= mid] or ks
    return ks[0]


PAUSE_DEPTH = 0.3


def cycle_bounds(
    t: np.ndarray, v: np.ndarray, lateral: np.ndarray, attempts: list[Attempt], p: PhaseParams
) -> list[tuple[tuple[float, ...], bool]]:
    """The six boundaries of each attempt's cycle and whether an end was cut by the recording.

    Between one release and the next grasp the cycle boundary is the slowest pause; before the
    first grasp it is where the hand left rest (or the slowest pause within ``max_reach_s``),
    after the last release where it came to rest.
    """
    fps = 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else 22.0
    reach = max(2, round(p.max_reach_s * fps))
    last = len(t) - 1
    splits: list[tuple[float, bool]] = []
    for prev, nxt in itertools.pairwise(attempts):
        i0, i1 = prev.release_i[1], nxt.grasp_i[0]
        k = _pause(v, i0, i1, lateral)
        splits.append(
            ((float(t[k]) if k is not None else 0.5 * (prev.release_s[1] + nxt.grasp_s[0])), False)
        )
    first, final = attempts[0], attempts[-1]
    i1 = first.grasp_i[0]
    i0 = max(0, i1 - reach)
    rest = np.nonzero(v[i0 : i1 + 1] < p.rest_speed_m_s)[0]
    k = i0 + int(rest.max()) if len(rest) else _pause(v, i0, i1, lateral)
    start = (float(t[k]), False) if k is not None else (float(t[i0]), True)
    i0 = final.release_i[1]
    i1 = min(last, i0 + reach)
    rest = np.nonzero(v[i0 : i1 + 1] < p.rest_speed_m_s)[0]
    k = i0 + int(rest.min()) if len(rest) else _pause(v, i0, i1, lateral)
    end = (float(t[k]), False) if k is not None else (float(t[i1]), True)
    edges = [start, *splits, end]
    out: list[tuple[tuple[float, ...], bool]] = []
    for n, a in enumerate(attempts):
        s, e = edges[n], edges[n + 1]
        bounds = (min(s[0], a.grasp_s[0]), *a.grasp_s, *a.release_s, max(e[0], a.release_s[1]))
        out.append((bounds, s[1] or e[1]))
    return out
