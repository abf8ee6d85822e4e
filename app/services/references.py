"""Healthy subjects and reference versions (build, activate, re-score)."""

from __future__ import annotations

import datetime as dt

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.models import (
    HealthySubject,
    Patient,
    Recording,
    ReferenceMember,
    ReferenceSet,
    RefStatus,
    Status,
    User,
    utcnow,
)
from app.schemas import FormError, HealthySubjectForm


def create_subject(session: Session, *, data: HealthySubjectForm) -> HealthySubject:
    """A healthy subject from a parsed form; flushed, not committed.

    Raises:
        FormError: a subject with this code already exists.
    """
    if session.scalar(select(HealthySubject.id).where(HealthySubject.code == data.code)):
        raise FormError("A healthy subject with this code already exists.")
    subject = HealthySubject(**data.model_dump())
    session.add(subject)
    session.flush()
    return subject


def list_subjects(session: Session) -> list[HealthySubject]:
    return list(session.scalars(select(HealthySubject).order_by(HealthySubject.code)))


def analysed_healthy_recordings(session: Session) -> list[Recording]:
    q = (
        select(Recording)
        .where(Recording.healthy_subject_id.is_not(None), Recording.status == Status.done.value)
        .order_by(Recording.healthy_subject_id, Recording.id)
    )
    return list(session.scalars(q))


def next_version(session: Session) -> str:
    n = (session.scalar(select(func.count(ReferenceSet.id))) or 0) + 1
    return f"R{n:03d}-{dt.date.today():%Y%m%d}"


def create_reference_set(
    session: Session,
    *,
    recording_ids: list[int],
    user: User | None,
    params: dict[str, object] | None = None,
    synthetic: bool = False,
) -> ReferenceSet:
    """A ``building`` reference row with its members (the caller commits, then enqueues).
    One synthetic member makes the whole reference synthetic."""
    recs = list(session.scalars(select(Recording).where(Recording.id.in_(recording_ids))))
    recs = [r for r in recs if r.healthy_subject_id is not None and r.status == Status.done.value]
    if not recs:
        raise FormError("Select at least one analysed healthy recording.")
    subjects = {r.healthy_subject_id for r in recs}
    if len(subjects) < 2:
        raise FormError("A reference needs recordings from at least two healthy subjects.")
    ref = ReferenceSet(
        version=next_version(session),
        status=RefStatus.building.value,
        params=params or {},
        created_by_id=user.id if user else None,
        synthetic=synthetic or any(r.synthetic for r in recs),
    )
    session.add(ref)
    session.flush()
    for r in recs:
        assert r.healthy_subject_id is not None
        session.add(
            ReferenceMember(
                reference_set_id=ref.id, healthy_subject_id=r.healthy_subject_id, recording_id=r.id
            )
        )
    session.flush()
    return ref


def real_patients(session: Session) -> int:
    """How many patients are real (not synthetic)."""
    q = select(func.count(Patient.id)).where(Patient.synthetic.is_(False))
    return session.scalar(q) or 0


def synthetic_refusal(session: Session, *, reference: ReferenceSet) -> str | None:
    """Why ``reference`` may not become the active one, if it is synthetic and this clinic has
    real patients (they would be scored against generated data); None when it may."""
    if not reference.synthetic:
        return None
    n = real_patients(session)
    if not n:
        return None
    return (
        f"Reference {reference.version} is SYNTHETIC (built from generated data, not real "
        f"people) and this clinic has {n} real patient{'s' if n != 1 else ''}: real patients "
        "are never scored against a synthetic reference. Build one from real healthy "
        "recordings; to explore synthetic data, use `bbt demo` (a separate demo clinic)."
    )


def activate(session: Session, *, reference: ReferenceSet) -> None:
    """Make ``reference`` the active one (the previous one is retired; not committed).

    Raises:
        FormError: it is not built, or it is synthetic and the clinic has real patients.
    """
    if reference.status not in (RefStatus.ready.value, RefStatus.retired.value):
        raise FormError("Only a built (ready or retired) reference can be activated.")
    refusal = synthetic_refusal(session, reference=reference)
    if refusal:
        raise FormError(refusal)
    for other in session.scalars(
        select(ReferenceSet).where(ReferenceSet.status == RefStatus.active.value)
    ):
        other.status = RefStatus.retired.value
    reference.status = RefStatus.active.value
    reference.activated_at = utcnow()


def list_references(session: Session) -> list[ReferenceSet]:
    return list(session.scalars(select(ReferenceSet).order_by(ReferenceSet.id.desc())))
