"""What a deviation score means: the healthy range, the smallest real change, plain words.

Pure functions over a reference's healthy leave-subject-out scores (DESIGN §3.5: each healthy
recording scored against the other subjects, so these are the scores healthy people get).

- The healthy band is the 5th–95th percentile of those scores, with their median.
- The smallest change that is more than noise is the 95 % minimal detectable change,
  MDC95 = 1.96 × √2 × SEM. SEM is the within-subject standard deviation where some healthy
  subjects have two or more recordings (test–retest); otherwise the standard deviation of all
  healthy scores, which also holds the differences *between* people and so overestimates the
  noise (the threshold is then conservative, and is labelled so).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

Z95_SQRT2 = 1.96 * math.sqrt(2.0)

D_WORDS = (
    "D: the average distance from each of this recording's frames to its 15 most similar "
    "healthy frames, measured over the 13 joint-angle features (9 finger posture components, "
    "shoulder, elbow, wrist and trunk), in degrees."
)
B_WORDS = (
    "B: the same average distance for the healthy frames themselves, each compared only with "
    "other healthy people (leave-subject-out): how far healthy people typically are from one "
    "another. Score = D / B."
)


@dataclass(frozen=True)
class HealthyRange:
    """The healthy recordings' scores summarised.

    Attributes:
        low, median, high: 5th, 50th and 95th percentile of the healthy scores (unitless).
        n_recordings, n_subjects: how many healthy recordings and people they come from.
        mdc: the smallest change in score that is more than noise (MDC95), or None.
        mdc_method: how ``mdc`` was obtained, in words.
    """

    low: float
    median: float
    high: float
    n_recordings: int
    n_subjects: int
    mdc: float | None
    mdc_method: str


def minimal_change(scores: np.ndarray, subjects: Sequence[str]) -> tuple[float | None, str]:
    """MDC95 of healthy scores (N,) of recordings of ``subjects`` (N,), and how it was found."""
    scores = np.asarray(scores, dtype=float)
    ok = np.isfinite(scores)
    scores, subj = scores[ok], np.asarray(subjects)[ok]
    if len(scores) < 2:
        return None, "too few healthy recordings to estimate the noise"
    ss, dof, repeated = 0.0, 0, 0
    for s in np.unique(subj):
        x = scores[subj == s]
        if len(x) >= 2:
            ss += float(((x - x.mean()) ** 2).sum())
            dof += len(x) - 1
            repeated += 1
    if dof > 0:
        sem = math.sqrt(ss / dof)
        return Z95_SQRT2 * sem, (
            f"test–retest: from how much recordings of the same healthy person differ, "
            f"{repeated} healthy subject{'s' if repeated != 1 else ''} with two or more "
            "recordings; 1.96 × √2 × within-person SD"
        )
    sd = float(np.std(scores, ddof=1))
    return Z95_SQRT2 * sd, (
        "from the spread of healthy scores: no healthy person has two recordings, so this "
        "includes differences between people and overestimates the noise, a conservative "
        "threshold"
    )


def healthy_range(scores: np.ndarray, subjects: Sequence[str]) -> HealthyRange | None:
    """The band and the noise threshold of healthy scores (N,); None without any."""
    scores = np.asarray(scores, dtype=float).ravel()
    finite = scores[np.isfinite(scores)]
    if len(finite) == 0:
        return None
    low, median, high = (float(v) for v in np.percentile(finite, [5, 50, 95]))
    mdc, method = minimal_change(scores, subjects)
    n_subjects = len(set(np.asarray(subjects)[np.isfinite(scores)].tolist()))
    return HealthyRange(low, median, high, len(finite), n_subjects, mdc, method)


def sentence(score: float, rng: HealthyRange | None) -> str:
    """One plain-language sentence on where ``score`` lies."""
    what = (
        f"A score of {score:.2f} means this recording's movement is on average {score:.2f} "
        "times as far from the most similar healthy movement as healthy people are from "
        "one another."
    )
    if rng is None:
        return what + " (No healthy range is available to compare it with.)"
    if score > rng.high:
        where = (
            f"That is above the healthy range ({rng.low:.2f}–{rng.high:.2f}): the movement "
            "differs from healthy movement."
        )
    elif score >= rng.median:
        where = (
            f"That is within the healthy range ({rng.low:.2f}–{rng.high:.2f}), at or above the "
            f"healthy median {rng.median:.2f}."
        )
    else:
        where = (
            f"That is below the healthy median {rng.median:.2f}: the movement is at least as "
            "close to healthy movement as a typical healthy person's (not 'better than "
            "healthy')."
        )
    return f"{what} {where}"


def below_median_words(rng: HealthyRange) -> str:
    return (
        f"A score below the healthy median ({rng.median:.2f}) means the movement is as close "
        "to healthy movement as a typical healthy person's; it is not better than healthy."
    )


def change_verdict(delta: float, mdc: float | None) -> str:
    """'change' when |delta| exceeds the noise threshold, 'within noise' if not, '' unknown."""
    if mdc is None or not math.isfinite(delta):
        return ""
    return "change" if abs(delta) > mdc else "within noise"
