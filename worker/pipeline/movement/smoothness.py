"""Movement smoothness of one speed profile: SPARC and log dimensionless jerk.

Both follow Balasubramanian, Melendez-Calderon, Roby-Brami & Burdet (2015), "On the analysis of
movement smoothness", J NeuroEng Rehabil 12:112 (SPARC first in Balasubramanian et al. 2012,
IEEE TBME 59:2126). Both are dimensionless and more negative for a less smooth movement; a
single minimum-jerk reach has SPARC ≈ -1.4 and LDLJ ≈ -6.
"""

from __future__ import annotations

import math

import numpy as np


def sparc(
    speed: np.ndarray, fs: float, cutoff_hz: float = 10.0, amp_threshold: float = 0.05,
    pad_level: int = 4,
) -> float:  # fmt: skip
    """Spectral arc length of a speed profile.

    Args:
        speed: (T,) hand speed, any unit (the spectrum is normalised), T >= 3.
        fs: sampling rate, Hz.
        cutoff_hz: highest frequency considered (10 Hz in the paper; capped at fs/2).
        amp_threshold: the adaptive cut-off drops the spectrum's tail below this normalised
            amplitude.
        pad_level: zero padding, as powers of two beyond the next one above T.

    Returns:
        SPARC (<= 0; closer to 0 = smoother); NaN for a profile too short or all zero.
    """
    v = np.asarray(speed, dtype=float)
    if v.ndim != 1 or len(v) < 3 or not np.isfinite(v).all() or not np.any(v > 0):
        return math.nan
    n_fft = int(2 ** (math.ceil(math.log2(len(v))) + pad_level))
    freq = np.arange(n_fft) * fs / n_fft
    mag = np.abs(np.fft.fft(v, n_fft))
    mag = mag / mag.max()
    keep = freq <= min(cutoff_hz, fs / 2)
    f_sel, m_sel = freq[keep], mag[keep]
    above = np.nonzero(m_sel >= amp_threshold)[0]
    f_sel, m_sel = f_sel[above[0] : above[-1] + 1], m_sel[above[0] : above[-1] + 1]
    if len(f_sel) < 2:
        return math.nan
    df = np.diff(f_sel) / (f_sel[-1] - f_sel[0])
    return float(-np.sum(np.sqrt(df**2 + np.diff(m_sel) ** 2)))


def log_dimensionless_jerk(velocity: np.ndarray, fs: float) -> float:
    """Log dimensionless jerk (LDLJ-V) of a movement.

    Args:
        velocity: (T, D) hand velocity, any length unit per second, T >= 4.
        fs: sampling rate, Hz.

    Returns:
        -ln( (t2 - t1)^3 / v_peak^2 * ∫ |d²v/dt²|² dt ) (<= about -3; closer to 0 = smoother);
        NaN for a movement too short or standing still.
    """
    vel = np.asarray(velocity, dtype=float)
    if vel.ndim == 1:
        vel = vel[:, None]
    if len(vel) < 4 or not np.isfinite(vel).all():
        return math.nan
    dt = 1.0 / fs
    peak = float(np.linalg.norm(vel, axis=1).max())
    if peak <= 0:
        return math.nan
    jerk = np.gradient(np.gradient(vel, dt, axis=0), dt, axis=0)
    duration = (len(vel) - 1) * dt
    integral = float(np.sum(np.sum(jerk**2, axis=1)) * dt)
    if integral <= 0:
        return math.nan
    return float(-math.log(duration**3 / peak**2 * integral))
