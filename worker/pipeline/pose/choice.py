"""Which of the people found is the patient, which cue decided, and how clear it was (issue 10).

Rules (``choose_patient``):
    behind_box: the BBT box was located: the person whose shoulders are above the box and over
        its middle.
    frontal_central_largest: otherwise a weighted sum of cues, each in [0, 1]: frontal (nose
        midway between seen shoulders), central (shoulder midpoint near the image's vertical
        midline) and size (shoulder width relative to the largest person).

The cues are scored on every sampled frame where the person was seen and averaged, rather than
read off one representative sighting: a single sample's shoulder width or nose position is
noisy (on the composites of real people, a person's shoulder width varied by 20 % between
samples).

How clear the choice was (``margin``, 0 = a tie, 1 = nobody else): the top two people's
relative score gap, times how consistently the chosen person beat the runner-up on the
sampled frames where both were seen (``2 * wins - 1``; 0 when they win half the samples each).
A choice whose lead flips from sample to sample is a guess, whatever the average says.
``decided_by`` names the cue that contributed most to the lead.

Units: recording px; image_size (width, height) px.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from worker.pipeline.people import Person, Track

WEIGHTS = {"frontal": 0.4, "central": 0.3, "size": 0.3}


@dataclass(frozen=True)
class Choice:
    """The patient chosen among tracks.

    Attributes:
        index: into the tracks (None when there are none).
        rule: "behind_box" | "frontal_central_largest" | "only_person" | "none".
        margin: in [0, 1], how clear (module docstring).
        scores: per track, under the rule that decided.
        decided_by: the cue with the largest share of the lead ("frontal", "central", "size",
            "box", or "" when nobody else was in view).
        wins: fraction of the samples seen with the runner-up on which the chosen person
            scored higher (1.0 when never seen together).
    """

    index: int | None
    rule: str
    margin: float
    scores: list[float]
    decided_by: str = ""
    wins: float = 1.0


def typical(t: Track) -> Person:
    """The track's sighting with the median shoulder width (a representative pose)."""
    seen = [p for p in t.at if p is not None]
    return sorted(seen, key=lambda p: p.scale_px)[len(seen) // 2]


def cues(p: Person, width: float, biggest: float) -> dict[str, float]:
    """Frontal, central and size cues in [0, 1] of one sighting (``biggest`` px = the largest
    shoulder width among the people compared)."""
    return {
        "frontal": float(p.frontal),
        "central": max(0.0, 1.0 - abs(float(p.centre[0]) - width / 2) / (width / 2)),
        "size": float(p.scale_px) / max(biggest, 1e-6),
    }


def _score(c: dict[str, float]) -> float:
    return sum(WEIGHTS[k] * v for k, v in c.items())


def _box_score(p: Person, box_px: np.ndarray) -> float:
    """Seated behind the box: shoulders above the box, horizontally over its middle."""
    bx = float(np.mean(box_px[:, 0]))
    span = max(float(np.ptp(box_px[:, 0])), 1.0)
    top = float(box_px[:, 1].min())
    return max(0.0, 1.0 - abs(float(p.centre[0]) - bx) / span) * (1.0 if p.centre[1] < top else 0.3)


def choose_patient(
    tracks: list[Track], image_size: tuple[int, int], box_px: np.ndarray | None = None
) -> Choice:
    """The patient among ``tracks`` (rules in the module docstring).

    Args:
        tracks: people across the sampled frames (recording px).
        image_size: (width, height) px.
        box_px: (4, 2) px outline of the BBT box when calibration located it, else None.
    """
    if not tracks:
        return Choice(None, "none", 0.0, [])
    w = float(image_size[0])
    n = len(tracks[0].at)
    box = box_px is not None and len(box_px) == 4 and np.isfinite(box_px).all()
    biggest = max(typical(t).scale_px for t in tracks)
    # per[i][k]: track i's score on sample k (NaN where unseen); cue[i]: its mean cues.
    per = np.full((len(tracks), n), np.nan)
    mean_cues: list[dict[str, float]] = []
    for i, t in enumerate(tracks):
        seen = [(k, p) for k, p in enumerate(t.at) if p is not None]
        cs = [cues(p, w, biggest) for _, p in seen]
        mean_cues.append({c: float(np.mean([x[c] for x in cs])) for c in WEIGHTS})
        for (k, p), c in zip(seen, cs, strict=True):
            per[i, k] = _box_score(p, box_px) if box else _score(c)  # type: ignore[arg-type]
    seen_frac = np.isfinite(per).mean(axis=1)
    # Someone seen on few samples is less likely the seated patient.
    scores = [float(np.nanmean(per[i])) * (0.5 + 0.5 * seen_frac[i]) for i in range(len(tracks))]
    rule = "behind_box" if box else "frontal_central_largest"
    order = np.argsort(scores)[::-1]
    best = int(order[0])
    rounded = [round(s, 3) for s in scores]
    if len(tracks) == 1:
        return Choice(best, "only_person", 1.0, rounded)
    second = int(order[1])
    both = np.isfinite(per[best]) & np.isfinite(per[second])
    wins = float((per[best, both] > per[second, both]).mean()) if both.any() else 1.0
    gap = (scores[best] - scores[second]) / max(scores[best], 1e-6)
    margin = gap * float(np.clip(2.0 * wins - 1.0, 0.0, 1.0))
    lead = {c: WEIGHTS[c] * (mean_cues[best][c] - mean_cues[second][c]) for c in WEIGHTS}
    decided_by = "box" if box else max(lead, key=lambda c: lead[c])
    return Choice(best, rule, round(float(margin), 3), rounded, decided_by, round(wins, 3))
