"""Holds of the finger angles flattened by total variation (issue 14, part of ``filtering``).

A grasp cycle holds the fingers' shape between closures that last ~0.2 s. Where the 2D says
nothing, the finger keypoints are low-passed at 6 Hz, which keeps a closure's speed but also
keeps the depth noise on holds too short for any 2D window to call still (0.3 s); a range or a
peak then reads that noise as motion. 1-D total-variation denoising of each joint angle,

    x = argmin ½ Σ (x_t - y_t)² + Σ λ_t |x_{t+1} - x_t|,

leaves a monotone stretch as it is (its variation is its end-to-end change, whatever x does in
between) and flattens the wiggles of a hold: edges kept, plateaus flat. It also clips every
short extreme by about 2λ / its length, so λ_t is full only where the finger's 2D shape holds
from frame t to t+1 to within a small share of the palm, and 0 where it clearly moves
(``shape_steps``; a movement's frames are not tied to the hold beside them), and
a plateau over which the angle has a trend is given back (TV makes a staircase of a slow
movement, ``untilted``). The angles are set back into the keypoints by turning each joint's
distal chain in its bending plane (``bend_to``): bone lengths, the MCPs and so the wrist angle
stay as filtered. ``flatten_holds`` does one finger.

``tv_denoise`` solves TV for all columns at once by FISTA on the dual (projected gradient with
Nesterov steps; Beck & Teboulle 2009), a fixed number of vectorised iterations.
"""

from __future__ import annotations

import warnings

import numpy as np

from worker.pipeline.filtering_modes import runs


def tv_denoise(y: np.ndarray, lam: np.ndarray | float, iterations: int = 200) -> np.ndarray:
    """1-D total-variation denoising of each column of ``y``.

    Args:
        y: (T, D) series (no NaN); lam: λ ≥ 0 in y's units, a scalar, (D,) per column or
            (T-1, D) per difference (0 there: the two sides are not tied); iterations: FISTA
            steps (a plateau of n frames settles in about n² / 4; 200 settle short holds).

    Returns:
        (T, D) the minimiser of ½‖x - y‖² + Σ λ|Δx| per column (approximately).

    Example: ``tv_denoise(np.r_[np.zeros(10), np.ones(10)][:, None], 1.0)`` ≈ 0.1 then 0.9.
    """
    y = np.asarray(y, dtype=float)
    if len(y) < 2 or not (np.asarray(lam) > 0).any():
        return y.copy()
    p = np.zeros((len(y) - 1, *y.shape[1:]))  # dual: one per difference, |p| <= lam
    lam = np.broadcast_to(np.asarray(lam, dtype=float), p.shape)
    q, t = p.copy(), 1.0
    for _ in range(iterations):
        x = y.copy()  # x = y - Dᵀq
        x[:-1] += q
        x[1:] -= q
        p_next = np.clip(q + 0.25 * np.diff(x, axis=0), -lam, lam)
        t_next = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * t * t))
        q = p_next + ((t - 1.0) / t_next) * (p_next - p)
        p, t = p_next, t_next
    x = y.copy()
    x[:-1] += p
    x[1:] -= p
    return x


def chain_angles(pts: np.ndarray) -> np.ndarray:
    """(T, K-2) degrees: the unsigned angle between consecutive segments of chains ``pts``
    (T, K, 3) (``kinematics.finger_angles``' definition; NaN where a segment is ~0 or NaN)."""
    from worker.pipeline.kinematics import angle_between  # kinematics imports filtering

    return angle_between(pts[:, 1:-1] - pts[:, :-2], pts[:, 2:] - pts[:, 1:-1])


def bend_to(pts: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Chains ``pts`` (T, K, 3) with each joint's angle (``chain_angles``) set to ``target``
    (T, K-2) degrees, by turning the rest of the chain rigidly about that joint in the plane
    of its two segments, proximal joints first: segment lengths, the joints before and the
    angles after each joint stay as they were. A straight joint (no plane) or NaN: unchanged.
    """
    out = np.array(pts, dtype=float)
    for k in range(pts.shape[1] - 2):
        here = out[:, k + 1]
        u, v = here - out[:, k], out[:, k + 2] - here
        n = np.cross(u, v)
        size = np.linalg.norm(n, axis=-1)
        delta = np.radians(target[:, k] - chain_angles(out[:, k : k + 3])[:, 0])
        turn = (size > 1e-12) & np.isfinite(delta)
        n = np.where(turn[:, None], n / np.where(turn, size, 1.0)[:, None], 0.0)
        delta = np.where(turn, delta, 0.0)
        c, s = np.cos(delta)[:, None, None], np.sin(delta)[:, None, None]
        r = out[:, k + 2 :] - here[:, None]  # Rodrigues about n through the joint
        nn = n[:, None]
        dot = np.sum(nn * r, axis=-1, keepdims=True)
        out[:, k + 2 :] = here[:, None] + r * c + np.cross(nn, r) * s + nn * dot * (1 - c)
    return out


def shape_steps(image: np.ndarray, span: int = 1) -> np.ndarray:
    """(T-1,) px per frame: how much a chain's 2D shape, image (T, K, 2) px, changes from each
    frame to the next: the largest change of a distance between two of its points (in-plane
    turns and shifts of the whole hand change none), between the means of the ``span`` frames
    up to it and the ``span`` frames after it, over ``span`` (averages the 2D jitter out of a
    steady movement; the recording's ends repeated); NaN next to a missing frame."""
    i, j = np.triu_indices(image.shape[1], 1)
    d = np.linalg.norm(image[:, i] - image[:, j], axis=-1)  # (T, P)
    d = np.pad(d, ((span - 1, span - 1), (0, 0)), mode="edge")
    mean = np.lib.stride_tricks.sliding_window_view(d, span, axis=0).mean(axis=-1)
    n = len(image) - 1  # mean[t]: frames t-span+1 .. t; mean[t + span]: t+1 .. t+span
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows
        return np.asarray(np.abs(mean[span : span + n] - mean[:n]).max(axis=1) / span)


def flatten_holds(
    chain: np.ndarray,
    raw: np.ndarray,
    image: np.ndarray,
    strength: float,
    still_px: float,
    span: int = 2,
    trend: float = 2.0,
    iterations: int = 200,
) -> np.ndarray:
    """One finger's filtered chain with its joint angles' holds flattened (``tv_denoise``).

    Args:
        chain: (T, K, 3) the finger's filtered chain (its parent point first: the wrist, or
            the thumb's CMC), NaN where not measured; raw: (T, K, 3) the same unfiltered;
            image: (T, K, 2) px the same in the image.
        strength: λ of each angle in its raw noise SDs (white noise from the second
            differences of its raw angle, 1.4826 × their MAD / √6, pooled over the tracks;
            0 = off).
        still_px: full λ between two frames whose 2D shape changes by at most this
            (``shape_steps`` over ``span`` frames each side), none where it changes by twice
            that, linear between.
        trend: a plateau over which the filtered angle's least-squares line changes by more
            than this many noise SDs is given back (``untilted``).
        iterations: FISTA steps.

    Returns:
        (T, K, 3): ``chain`` ``bend_to`` the denoised angles, each tracked run on its own.
    """
    if strength <= 0:
        return chain
    ang, raw_ang = chain_angles(chain), chain_angles(raw)
    both = np.isfinite(ang).all(axis=1) & np.isfinite(raw_ang).all(axis=1)
    pieces = [raw_ang[a:b] for a, b in runs(both) if b - a >= 3]
    if not pieces:
        return chain
    d2 = np.concatenate([x[2:] - 2 * x[1:-1] + x[:-2] for x in pieces])
    sd = 1.4826 * np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0) / np.sqrt(6.0)
    hold = np.clip(2.0 - shape_steps(image, span) / max(still_px, 1e-9), 0.0, 1.0)
    lam = strength * np.nan_to_num(hold)[:, None] * sd[None, :]  # (T-1, A)
    measured = np.isfinite(ang).all(axis=1)
    lam[~(measured[:-1] & measured[1:])] = 0.0  # each tracked run on its own, in one call
    filled = np.where(measured[:, None], ang, 0.0)
    flat = untilted(tv_denoise(filled, lam, iterations), filled, trend * sd)
    return bend_to(chain, np.where(measured[:, None], flat, ang))


def untilted(flat: np.ndarray, y: np.ndarray, most: np.ndarray) -> np.ndarray:
    """``flat`` (T, D), the TV of ``y`` (T, D), with each of its plateaus (runs of equal
    values) over which ``y``'s least-squares line changes by more than ``most`` (D,) given
    back to ``y``: a slow movement, not a hold."""
    out = flat.copy()
    for d in range(flat.shape[1]):
        same = np.abs(np.diff(flat[:, d])) <= 1e-6 * max(float(most[d]), 1e-9)
        for s, e in runs(same):
            n = e - s + 1  # frames s .. e
            if n < 3:  # two frames always have a slope
                continue
            k = np.arange(n) - (n - 1) / 2
            slope = float(k @ y[s : s + n, d]) / float(k @ k)
            if abs(slope) * (n - 1) > most[d]:
                out[s : s + n, d] = y[s : s + n, d]
    return out
