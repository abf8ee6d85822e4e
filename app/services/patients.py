"""Patients and visits."""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

from sqlalchemy import func, or_, select
from sqlalchemy.orm import Session

from app.models import Patient, Recording, Visit


class FormError(ValueError):
    pass


SEXES = ("female", "male", "other")
HAND_CHOICES = ("left", "right")


@dataclass(frozen=True)
class PatientRow:
    patient: Patient
    visits: int
    last_visit: dt.date | None


def _opt_int(value: str | None, label: str, lo: int, hi: int) -> int | None:
    if value is None or str(value).strip() == "":
        return None
    try:
        n = int(str(value).strip())
    except ValueError:
        raise FormError(f"{label} must be a whole number.") from None
    if not lo <= n <= hi:
        raise FormError(f"{label} must be between {lo} and {hi}.")
    return n


def _opt_choice(value: str | None, label: str, choices: tuple[str, ...]) -> str | None:
    if not value:
        return None
    if value not in choices:
        raise FormError(f"{label} must be one of: {', '.join(choices)}.")
    return value


def apply_patient_form(
    session: Session, *, patient: Patient | None, form: dict[str, str]
) -> Patient:
    """Validate a patient form and create or update the row (flushed, not committed)."""
    code = (form.get("code") or "").strip()
    if not code or len(code) > 64:
        raise FormError("The pseudonymous code is required (at most 64 characters).")
    clash = session.scalar(select(Patient.id).where(Patient.code == code))
    if clash is not None and (patient is None or clash != patient.id):
        raise FormError("Another patient already has this code.")
    this_year = dt.date.today().year
    values = {
        "code": code,
        "birth_year": _opt_int(form.get("birth_year"), "Birth year", 1900, this_year),
        "sex": _opt_choice(form.get("sex"), "Sex", SEXES),
        "dominant_hand": _opt_choice(form.get("dominant_hand"), "Dominant hand", HAND_CHOICES),
        "affected_side": _opt_choice(form.get("affected_side"), "Affected side", HAND_CHOICES),
        "diagnosis": (form.get("diagnosis") or "").strip()[:200] or None,
        "notes": (form.get("notes") or "").strip() or None,
    }
    if patient is None:
        patient = Patient(**values)
        session.add(patient)
    else:
        for k, v in values.items():
            setattr(patient, k, v)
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


def apply_visit_form(
    session: Session, *, patient: Patient, visit: Visit | None, form: dict[str, str]
) -> Visit:
    raw = (form.get("date") or "").strip()
    try:
        date = dt.date.fromisoformat(raw)
    except ValueError:
        raise FormError("Enter the visit date as YYYY-MM-DD.") from None
    fma = _opt_int(form.get("fma_ue"), "FMA-UE", 0, 66)
    notes = (form.get("notes") or "").strip() or None
    if visit is None:
        visit = Visit(patient_id=patient.id, date=date, fma_ue=fma, notes=notes)
        session.add(visit)
    else:
        visit.date, visit.fma_ue, visit.notes = date, fma, notes
    session.flush()
    return visit


def visit_recordings(session: Session, *, visit: Visit) -> list[Recording]:
    return list(session.scalars(select(Recording).where(Recording.visit_id == visit.id)))
