"""Finding and undoing what an old ``bbt demo`` left in a clinic's own database.

Before the demo got a var dir of its own it wrote into the clinic's database: a synthetic
reference made active (the admin's retired), synthetic healthy subjects and synthetic
patients beside the real ones. ``find`` lists that; ``fix`` undoes it without deleting
anything real:

- a synthetic active reference is retired (kept, labelled SYNTHETIC: scores name it), and the
  clinic's last activated real reference, if any, is made active again (the caller queues
  the re-score);
- synthetic patients (with only synthetic recordings) are written to an archive file under
  the demo's var dir, every row of theirs, then removed from the clinic's database;
- synthetic healthy subjects stay (a retired synthetic reference names them as members);
  reference builds already leave them out in a clinic with real data.
"""

from __future__ import annotations

import datetime as dt
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from app.models import (
    INCLUDE_DELETED,
    HealthySubject,
    Patient,
    Recording,
    ReferenceSet,
    RefStatus,
    Score,
    Visit,
)
from app.services.demo import real_data

ALL = {INCLUDE_DELETED: True}


@dataclass
class Pollution:
    """What is synthetic in a database that also holds real data (all empty when clean).

    Attributes:
        real: the real data found (``demo.real_data``), e.g. ["2 patients"].
        patients: codes of synthetic patients that hold only synthetic recordings.
        mixed_patients: codes of synthetic patients with a real recording (left alone).
        subjects: codes of synthetic healthy subjects.
        references: "version (status)" of synthetic references.
        active_synthetic: the active reference's version when it is synthetic, else None.
        restore: the version ``fix`` would make active again (the last activated real one).
        real_scored_synthetic: real recordings with a score against a synthetic reference.
    """

    real: list[str]
    patients: list[str] = field(default_factory=list)
    mixed_patients: list[str] = field(default_factory=list)
    subjects: list[str] = field(default_factory=list)
    references: list[str] = field(default_factory=list)
    active_synthetic: str | None = None
    restore: str | None = None
    real_scored_synthetic: int = 0

    @property
    def polluted(self) -> bool:
        """Real data beside what a fix would change: a synthetic active reference or synthetic
        patients (retired synthetic references and healthy subjects are only reported)."""
        fixable = self.active_synthetic or self.patients or self.mixed_patients
        return bool(self.real) and bool(fixable)

    def lines(self) -> list[str]:
        """The finding in plain words, one line each."""
        if not self.real:
            return ["No real data here: nothing to separate (a demo database?)."]
        if not (self.polluted or self.subjects or self.references):
            return [f"Clean: real data ({', '.join(self.real)}) and nothing synthetic."]
        head = (
            "SYNTHETIC rows to separate"
            if self.polluted
            else (
                "no synthetic patients and no synthetic active reference; kept, labelled SYNTHETIC"
            )
        )
        out = [f"This clinic database holds real data ({', '.join(self.real)}); {head}:"]
        if self.active_synthetic:
            again = (
                f"; {self.restore} (real) would be active again"
                if self.restore
                else ("; no real reference to restore: recordings stay unscored until one is built")
            )
            out.append(f"- the ACTIVE reference {self.active_synthetic} is synthetic{again}")
        if self.references:
            out.append(f"- synthetic references: {', '.join(self.references)}")
        if self.patients:
            out.append(f"- {len(self.patients)} synthetic patients: {', '.join(self.patients)}")
        if self.mixed_patients:
            out.append("- synthetic patients holding real recordings (left alone, check by hand): "
                       + ", ".join(self.mixed_patients))  # fmt: skip
        if self.subjects:
            out.append(f"- {len(self.subjects)} synthetic healthy subjects (kept; builds leave "
                       f"them out): {', '.join(self.subjects)}")  # fmt: skip
        if self.real_scored_synthetic:
            out.append(f"- {self.real_scored_synthetic} real recordings have a score against a "
                       "synthetic reference (kept; pages show the active one's)")  # fmt: skip
        return out


def find(session: Session) -> Pollution:
    """What an old ``bbt demo`` left among the clinic's real data (reads only)."""
    found = Pollution(real=real_data(session))
    for p in session.scalars(
        select(Patient).where(Patient.synthetic.is_(True)).order_by(Patient.id)
    ):
        real_recs = session.scalar(
            select(func.count(Recording.id))
            .join(Visit, Recording.visit_id == Visit.id)
            .where(Visit.patient_id == p.id, Recording.synthetic.is_(False))
            .execution_options(**ALL)
        )
        (found.mixed_patients if real_recs else found.patients).append(p.code)
    found.subjects = list(session.scalars(
        select(HealthySubject.code).where(HealthySubject.synthetic.is_(True)).order_by(HealthySubject.id)
    ))  # fmt: skip
    refs = session.scalars(select(ReferenceSet).order_by(ReferenceSet.id))
    for r in refs:
        if r.synthetic:
            found.references.append(f"{r.version} ({r.status})")
            if r.status == RefStatus.active.value:
                found.active_synthetic = r.version
    if found.active_synthetic:
        real = _last_real_reference(session)
        found.restore = real.version if real else None
    found.real_scored_synthetic = session.scalar(
        select(func.count(func.distinct(Score.recording_id)))
        .join(Recording, Recording.id == Score.recording_id)
        .join(ReferenceSet, ReferenceSet.id == Score.reference_set_id)
        .where(Recording.synthetic.is_(False), ReferenceSet.synthetic.is_(True))
        .execution_options(**ALL)
    ) or 0  # fmt: skip
    return found


def _last_real_reference(session: Session) -> ReferenceSet | None:
    """The real built reference activated last (the one the demo retired), or None."""
    q = (
        select(ReferenceSet)
        .where(
            ReferenceSet.synthetic.is_(False),
            ReferenceSet.status.in_((RefStatus.retired.value, RefStatus.ready.value)),
            ReferenceSet.activated_at.is_not(None),
        )
        .order_by(ReferenceSet.activated_at.desc(), ReferenceSet.id.desc())
    )
    return session.scalars(q).first()


def _row(obj: Any) -> dict[str, Any]:
    out = {}
    for col in obj.__table__.columns:
        v = getattr(obj, col.key)
        out[col.key] = v.isoformat() if isinstance(v, dt.date | dt.datetime) else v
    return out


def archive_patients(session: Session, *, codes: list[str]) -> dict[str, Any]:
    """Every row of these patients (visits, recordings with deleted ones, their scores) as a
    JSON-ready dict; artifact folders are named, not copied (they stay on disk)."""
    out: dict[str, Any] = {"patients": [], "visits": [], "recordings": [], "scores": []}
    for p in session.scalars(select(Patient).where(Patient.code.in_(codes))):
        out["patients"].append(_row(p))
        for v in session.scalars(select(Visit).where(Visit.patient_id == p.id)):
            out["visits"].append(_row(v))
            recs = session.scalars(
                select(Recording).where(Recording.visit_id == v.id).execution_options(**ALL)
            )
            for rec in recs:
                out["recordings"].append(_row(rec))
                for s in session.scalars(select(Score).where(Score.recording_id == rec.id)):
                    out["scores"].append(_row(s))
    return out


@dataclass(frozen=True)
class FixResult:
    archive: Path | None  # the archive of the removed synthetic patients
    removed_patients: list[str]
    retired: str | None  # the synthetic reference no longer active
    restored: ReferenceSet | None  # the real reference active again (queue its re-score)


def fix(session: Session, *, archive_dir: Path, now: dt.datetime | None = None) -> FixResult:
    """Undo the pollution ``find`` reports (flushed, not committed; the caller commits and
    then queues the re-score of ``restored``). Nothing real is changed but the active flag.

    Raises:
        ValueError: the database holds no real data (a demo database: nothing to separate).
    """
    from app.services import references

    found = find(session)
    if not found.real:
        raise ValueError("this database holds no real data: there is nothing to separate")
    retired = restored = None
    active = session.scalar(
        select(ReferenceSet).where(ReferenceSet.status == RefStatus.active.value)
    )
    if active is not None and active.synthetic:
        active.status = RefStatus.retired.value
        retired = active.version
        restored = _last_real_reference(session)
        if restored is not None:
            references.activate(session, reference=restored)
    archive = None
    if found.patients:
        now = now or dt.datetime.now(dt.UTC)
        archive_dir.mkdir(parents=True, exist_ok=True)
        archive = archive_dir / f"removed-from-clinic-{now:%Y%m%dT%H%M%S}.json"
        data = {"note": "SYNTHETIC rows an old `bbt demo` wrote into a clinic database, "
                "removed from it by `bbt demo --fix-clinic`", "written": now.isoformat(),
                **archive_patients(session, codes=found.patients)}  # fmt: skip
        archive.write_text(json.dumps(data, indent=1, default=str))
        ids = list(session.scalars(select(Patient.id).where(Patient.code.in_(found.patients))))
        session.flush()  # the reference changes above, before the objects leave the session
        session.expunge_all()  # bulk delete below: no stale objects in this session
        # the database cascades to visits, recordings (deleted ones too) and their scores
        session.execute(
            delete(Patient).where(Patient.id.in_(ids)).execution_options(synchronize_session=False)
        )
    session.flush()
    return FixResult(archive, list(found.patients), retired, restored)
