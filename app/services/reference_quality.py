"""Which healthy recordings are fit to join a reference, and whether a reference has enough
people to be meaningful.

A candidate is doubtful when its calibration is not trusted (the trunk angle is measured
against gravity only through the calibration), when few of its frames were tracked, when it is
much shorter than a Box and Block Test (60 s), when the analysis suspects the other hand was
the one tested, when its side label contradicts the subject's dominant hand, or when it is
synthetic in a clinic that holds real data. Doubtful candidates are left out of a build by
default, with the reasons shown; the admin can still tick them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy.orm import Session

from app.models import Recording
from app.services import references

MIN_SUBJECTS = 2  # leave-subject-out needs another subject for every frame
FEW_SUBJECTS = 10  # below this, who happens to be in the set moves B noticeably
PAPER_SUBJECTS = 48  # the paper's healthy reference
MIN_CONFIDENCE = 0.5  # calibration confidence readers trust when a summary has no "trusted"
MIN_VALID_FRACTION = 0.5  # the analysis warns below this too
MIN_DURATION_S = 20.0  # a Box and Block Test lasts 60 s
WRONG_HAND = "the one tested"  # worker.pipeline.result_warnings.wrong_hand_suspected's wording
SYNTHETIC_NOTICE = "Synthetic recording generated"  # worker.pipeline.synth.writer's warning


@dataclass(frozen=True)
class Candidate:
    """One analysed healthy recording offered for a build, with its quality."""

    recording: Recording
    subject: str  # the healthy subject's code
    trusted: bool  # calibration trusted
    calibration: str  # why (plain language)
    valid_fraction: float | None  # tracked frames / all frames
    duration_s: float | None
    warnings: list[str] = field(default_factory=list)
    doubts: list[str] = field(default_factory=list)  # why it is left out by default

    @property
    def ticked(self) -> bool:
        return not self.doubts


def _number(value: Any) -> float | None:
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def calibration_trust(cal: dict[str, Any]) -> tuple[bool, str]:
    """(trusted, why) from a calibration block (summary.json["calibration"], or the stored
    calibration's details plus method and confidence).

    Summaries from before the ``trusted`` key count as trusted when calibrated with a
    confidence of at least ``MIN_CONFIDENCE``.
    """
    conf = _number(cal.get("confidence"))
    method = str(cal.get("method") or "none")
    if "trusted" in cal:
        trusted = bool(cal["trusted"])
    else:
        trusted = bool(cal.get("calibrated")) and conf is not None and conf >= MIN_CONFIDENCE
    reason = str(cal.get("reason") or "").strip()
    if not reason:
        shown = f"{conf:.2f}" if conf is not None else "unknown"
        if not cal.get("calibrated"):
            reason = "not calibrated: the trunk angle is measured against the camera, not gravity"
        elif trusted:
            reason = f"{method}, confidence {shown}"
        else:
            reason = f"{method}, confidence {shown} (below {MIN_CONFIDENCE})"
    return trusted, reason


def doubts(
    *,
    trusted: bool,
    calibration: str,
    valid_fraction: float | None,
    duration_s: float | None,
    warnings: list[str],
    hand: str,
    side: str | None,
    dominant_hand: str | None,
    synthetic_among_real: bool,
) -> list[str]:
    """Plain-language reasons to leave a healthy recording out of a reference by default."""
    out = []
    if synthetic_among_real:
        out.append("synthetic (generated data, not a real person) in a clinic with real data")
    if not trusted:
        out.append(f"calibration not trusted ({calibration})")
    if valid_fraction is not None and valid_fraction < MIN_VALID_FRACTION:
        out.append(f"only {valid_fraction:.0%} of frames tracked (needs {MIN_VALID_FRACTION:.0%})")
    if duration_s is not None and duration_s < MIN_DURATION_S:
        out.append(
            f"{duration_s:.0f} s long, shorter than {MIN_DURATION_S:.0f} s "
            "(a Box and Block Test lasts 60 s)"
        )
    out += [f"wrong hand suspected: {w}" for w in warnings if WRONG_HAND in w]
    labelled = dominant_hand in ("left", "right") and side in ("dominant", "non-dominant")
    if labelled and (hand == dominant_hand) != (side == "dominant"):
        out.append(
            f"labelled {side}, but the {hand} hand is this subject's "
            f"{'dominant' if hand == dominant_hand else 'non-dominant'} one"
        )
    return out


def candidate(rec: Recording, *, real_data: bool) -> Candidate:
    """The quality of one analysed healthy recording (from its rows; no file is read)."""
    cal_row = rec.calibration
    cal: dict[str, Any] = dict((cal_row.details or {}) if cal_row else {})
    if cal_row is not None:
        cal.update(method=cal_row.method, confidence=cal_row.confidence)
    trusted, why = calibration_trust(cal)
    series = rec.angle_series
    valid = _number(series.valid_fraction) if series else None
    warnings = [str(w) for w in ((series.warnings or {}).get("items", []) if series else [])]
    if rec.synthetic:  # its SYNTHETIC badge says so already
        warnings = [w for w in warnings if not w.startswith(SYNTHETIC_NOTICE)]
    duration = _number((rec.media or {}).get("duration_s"))
    if duration is None and series is not None and series.fps:
        duration = series.frames_total / series.fps
    subject = rec.healthy_subject
    found = doubts(
        trusted=trusted,
        calibration=why,
        valid_fraction=valid,
        duration_s=duration,
        warnings=warnings,
        hand=rec.hand,
        side=rec.side,
        dominant_hand=subject.dominant_hand if subject else None,
        synthetic_among_real=rec.synthetic and real_data,
    )
    code = subject.code if subject else f"H{rec.healthy_subject_id}"
    return Candidate(rec, code, trusted, why, valid, duration, warnings, found)


def candidates(session: Session) -> list[Candidate]:
    """Every analysed healthy recording, with its quality, in subject order."""
    from app.services.demo import real_data

    real = bool(real_data(session))
    recs = references.analysed_healthy_recordings(session)
    return [candidate(r, real_data=real) for r in recs]


@dataclass(frozen=True)
class SubjectAdvice:
    level: str  # "error" (cannot build), "warning" (few: provisional), "info", "ok"
    text: str


def subject_advice(n: int) -> SubjectAdvice:
    """What ``n`` healthy subjects mean for a reference built from them."""
    if n < MIN_SUBJECTS:
        return SubjectAdvice(
            "error",
            f"A reference needs analysed recordings of at least {MIN_SUBJECTS} healthy subjects "
            f"(each frame is compared with the other subjects); {n} selected.",
        )
    if n < FEW_SUBJECTS:
        return SubjectAdvice(
            "warning",
            f"Only {n} healthy subjects; the paper's reference had {PAPER_SUBJECTS}. With so "
            "few, the baseline B and the healthy range depend on which people happen to be in "
            "the set: adding or leaving out one person can move every score by several percent "
            "or more (the reference's page shows by how much once it is built). Treat its "
            "scores as provisional and add healthy subjects.",
        )
    if n < PAPER_SUBJECTS:
        return SubjectAdvice(
            "info",
            f"{n} healthy subjects (the paper used {PAPER_SUBJECTS}). The reference's page "
            "shows how much B moves when any one subject is left out.",
        )
    return SubjectAdvice("ok", f"{n} healthy subjects (the paper used {PAPER_SUBJECTS}).")
