"""Patients and visits."""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

from sqlalchemy import func, or_, select
from sqlalchemy.orm import Session

from app.models import Patient, Visit
from app.schemas import FormError, PatientForm, VisitForm

__all__ = ["FormError", "PatientRow", "save_patient", "save_visit", "search_patients"]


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
