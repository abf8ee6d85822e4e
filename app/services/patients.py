"""Patients and visits."""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

from sqlalchemy import func, or_, select
from sqlalchemy.orm import Session

from app.models import (
    Patient,
    Recording,
    RecordingCalibration,
    ReferenceSet,
    RefStatus,
    Score,
    Visit,
)
from app.schemas import FormError, PatientForm, VisitForm

__all__ = [
    "FormError", "PatientRow", "Trend", "latest_scores", "save_patient", "save_visit",
    "search_patients",
]  # fmt: skip


@dataclass(frozen=True)
class PatientRow:
    patient: Patient
    visits: int
    last_visit: dt.date | None


def save_patient(session: Session, *, patient: Patient | None, data: PatientForm) -> Patient:
    """Create (``patient`` None) or update a patient from a parsed form; flushed, not committed.

    Raises:
        FormError: another patient already has this code.
    """
    clash = session.scalar(select(Patient.id).where(Patient.code == data.code))
    if clash is not None and (patient is None or clash != patient.id):
        raise FormError("Another patient already has this code.")
    if patient is None:
        patient = Patient()
        session.add(patient)
    for name, value in data.model_dump().items():
        setattr(patient, name, value)
    session.flush()
    return patient


def search_patients(
    session: Session, *, q: str = "", limit: int = 50, offset: int = 0
) -> tuple[list[PatientRow], int]:
    """Patients whose code or diagnosis contains ``q``, newest first, with visit counts."""
    where = []
    if q.strip():
        like = f"%{q.strip().lower()}%"
        where.append(
            or_(func.lower(Patient.code).like(like), func.lower(Patient.diagnosis).like(like))
        )
    total = session.scalar(select(func.count(Patient.id)).where(*where)) or 0
    visits = (
        select(
            Visit.patient_id, func.count(Visit.id).label("n"), func.max(Visit.date).label("last")
        )
        .group_by(Visit.patient_id)
        .subquery()
    )
    q_rows = (
        select(Patient, visits.c.n, visits.c.last)
        .outerjoin(visits, visits.c.patient_id == Patient.id)
        .where(*where)
        .order_by(Patient.code)
        .limit(limit)
        .offset(offset)
    )
    rows = [PatientRow(p, n or 0, last) for p, n, last in session.execute(q_rows)]
    return rows, total


@dataclass(frozen=True)
class Trend:
    """A patient's latest score on one side and its change from that side's previous visit."""

    side: str
    score: float
    date: dt.date
    delta: float | None  # None: only one scored visit
    uncalibrated: bool = False  # no calibration applied: the score is doubtful


def latest_scores(session: Session, *, patient_ids: list[int]) -> dict[int, Trend]:
    """The latest score against the active reference per patient (the more impaired side when
    it was recorded, else any), with its change from the previous visit; one query."""
    if not patient_ids:
        return {}
    q = (
        select(
            Visit.patient_id,
            Visit.date,
            Recording.side,
            Recording.hand,
            Score.ratio,
            RecordingCalibration.pitch_deg,
        )
        .join(Recording, Recording.visit_id == Visit.id)
        .join(Score, Score.recording_id == Recording.id)
        .outerjoin(RecordingCalibration, RecordingCalibration.recording_id == Recording.id)
        .join(ReferenceSet, ReferenceSet.id == Score.reference_set_id)
        .where(
            Visit.patient_id.in_(patient_ids),
            ReferenceSet.status == RefStatus.active.value,
            Score.ratio.is_not(None),
        )
        .order_by(Visit.patient_id, Visit.date, Recording.id)
    )
    series: dict[tuple[int, str], list[tuple[dt.date, float, bool]]] = {}
    for pid, day, side, hand, ratio, pitch in session.execute(q):
        if ratio is not None:  # a stored pitch is an applied one (a withheld one is not kept)
            series.setdefault((pid, side or hand), []).append((day, float(ratio), pitch is None))
    out: dict[int, Trend] = {}
    for (pid, side), pts in sorted(series.items(), key=lambda kv: kv[0][1] != "MI"):
        if pid in out:
            continue  # MI sorts first: the affected side's trend is the one listed
        day, score, uncalibrated = pts[-1]
        delta = score - pts[-2][1] if len(pts) > 1 else None
        out[pid] = Trend(side, score, day, delta, uncalibrated)
    return out


def save_visit(
    session: Session, *, patient: Patient, visit: Visit | None, data: VisitForm
) -> Visit:
    """Create (``visit`` None) or update a visit of ``patient``; flushed, not committed."""
    if visit is None:
        visit = Visit(patient_id=patient.id)
        session.add(visit)
    visit.date, visit.fma_ue, visit.notes = data.date, data.fma_ue, data.notes
    session.flush()
    return visit
