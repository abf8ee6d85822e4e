"""Step 6 of ``worker.pipeline.filtering`` (issue 14): the short holds' average.

Short holds: a grasp cycle holds the finger for ~0.3 s between 0.2 s closures: too short for
the 2D gates (``still_frames``, ``filtering_slow``) to call it still or slow, and the arm keeps
turning the hand meanwhile, so its 2D moves. There the 6 Hz low-pass passes the depth noise,
whose extremes read as range. The finger's own joint angles do not change during a hold,
whatever the arm does: ``hold_average`` averages the finger, in the palm's frame
(``palm_frames``), over the frames at most ``reach`` away whose joint angles all lie within
``sigmas`` noise SDs of the frame's own (the noise measured on the recording itself, capped in
degrees), and ``hold_weight`` says how much of that average replaces the 6 Hz output
(``filtering.smooth``). A moving finger changes its angles by many noise SDs from one frame to
the next: it keeps its own frame and the 6 Hz.
"""

from __future__ import annotations

import numpy as np

from worker.pipeline.filtering_core import interpolate, lowpass, segments


def palm_frames(
    rel: np.ndarray, ok: np.ndarray, fs: float, cutoff_hz: float, order: int, max_gap: int
) -> np.ndarray:
    """(T, 3, 3) rows = the palm's axes per frame (wrist to middle MCP; index to little MCP,
    made orthogonal; their normal), from rel (T, 21, 3) wrist-relative keypoints low-passed
    at ``cutoff_hz`` over the tracks of ok (T,) bool (NaN elsewhere): a hold's frames are
    aligned by how the hand turned, not by the palm's own depth noise."""
    mcp = np.full((len(rel), 9), np.nan)
    for a, b in segments(ok, max_gap):
        seg = interpolate(
            np.where(ok[a:b, None], rel[a:b][:, [5, 9, 17]].reshape(b - a, 9), np.nan)
        )
        mcp[a:b] = lowpass(seg, fs, cutoff_hz, order)
    index, middle, little = mcp[:, :3], mcp[:, 3:6], mcp[:, 6:]
    with np.errstate(all="ignore"):
        u = middle / np.linalg.norm(middle, axis=-1, keepdims=True)
        v = index - little
        v = v - (v * u).sum(-1, keepdims=True) * u
        v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return np.stack([u, v, np.cross(u, v)], axis=1)


def chain_angles(pts: np.ndarray, from_wrist: bool) -> np.ndarray:
    """(T, J-1 or J-2) radians between consecutive bones of a finger, pts (T, J, 3) relative to
    the wrist (the wrist starts the chain when ``from_wrist``: the long fingers' MCP angle)."""
    p = np.concatenate([np.zeros_like(pts[:, :1]), pts], axis=1) if from_wrist else pts
    bones = np.diff(p, axis=1)
    u, v = bones[:, :-1], bones[:, 1:]
    with np.errstate(all="ignore"):
        cos = (u * v).sum(-1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1))
    return np.asarray(np.arccos(np.clip(cos, -1.0, 1.0)))


def noise_sd(x: np.ndarray) -> np.ndarray:
    """(D,) white-noise SD per column of x (T, D) (NaN rows ignored), from the 25th percentile
    of its absolute second differences (σ√6 for white noise): movement inflates it less than
    the median, and a grasp cycle moves half the time."""
    d2 = np.abs(x[2:] - 2 * x[1:-1] + x[:-2])
    if not np.isfinite(d2).any():
        return np.zeros(x.shape[1])
    return np.asarray(np.nanpercentile(d2, 25, axis=0) / (0.3186 * np.sqrt(6)))


def hold_average(
    x: np.ndarray,
    frames: np.ndarray,
    reach: int,
    sigmas: float,
    from_wrist: bool,
    most_deg: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Average each frame of one finger with its neighbours of the same shape.

    Args:
        x: (T, J·3) the finger's wrist-relative 3D keypoints, metres (NaN where unused).
        frames: (T, 3, 3) the palm's axes (``palm_frames``): the average is taken there, so a
            hand the arm turns during a hold is averaged as the still finger it is.
        reach: at most this many frames each side.
        sigmas: a neighbour joins where every joint angle of the finger is within this many
            √2 × noise SDs (``noise_sd`` of the recording's angles) of the frame's own ...
        from_wrist: the finger's angle chain starts at the wrist (``chain_angles``).
        most_deg: ... and within this many degrees: where the depth noise is as large as a
            0.2 s closure's steps from frame to frame, the noise alone cannot tell them apart.
            Not only the frames next to it: one noisy frame in a hold does not cut it short.

    Returns:
        (T, J·3) the averages (NaN where x is); (T,) frames averaged in each (0 where NaN).
    """
    T = len(x)
    pts = x.reshape(T, -1, 3)
    loc = np.einsum("tij,tkj->tki", frames, pts)  # (T, J, 3) in the palm frame
    good = np.isfinite(loc).all(axis=(1, 2))
    ang = chain_angles(pts, from_wrist)
    good &= np.isfinite(ang).all(axis=1)
    count = good.astype(float)
    if good.sum() < 3 or reach < 1:
        return np.array(x, dtype=float), count
    tol = sigmas * np.sqrt(2.0) * np.maximum(noise_sd(np.where(good[:, None], ang, np.nan)), 1e-9)
    tol = np.minimum(tol, np.radians(most_deg))
    total = np.where(good[:, None, None], loc, 0.0)
    t = np.arange(T)

    def joins(k: int) -> np.ndarray:
        idx = np.clip(t + k, 0, T - 1)
        with np.errstate(invalid="ignore"):
            same = (np.abs(ang[idx] - ang) <= tol).all(axis=1)
        return good & (t + k >= 0) & (t + k < T) & good[idx] & same

    for k in range(1, reach + 1):
        for sign in (-1, 1):
            use = joins(sign * k)
            total[use] += loc[t[use] + sign * k]
            count[use] += 1
    mean = total / np.maximum(count, 1.0)[:, None, None]
    back = np.einsum("tji,tkj->tki", frames, mean)  # the palm frames are orthonormal
    out = np.array(x, dtype=float)
    out[good] = back[good].reshape(int(good.sum()), -1)
    return out, count


def hold_weight(count: np.ndarray, none: int, full: int) -> np.ndarray:
    """(T,) weight in [0, 1] of the hold average over the 6 Hz output: 0 up to ``none`` frames
    averaged, 1 from ``full``, linear between (a short average is mostly noise still)."""
    return np.asarray(np.clip((count - none) / max(full - none, 1), 0.0, 1.0))
