"""A labelled synthetic clinic: a synthetic healthy reference and synthetic patients.

Everything made here has ``synthetic=True`` and every page that shows it says SYNTHETIC.
The angle data come from ``worker.pipeline.synth`` (generated analysis folders, no video).

The demo never shares a database with a clinic: ``bbt demo`` and ``bbt serve --demo`` switch
to a var dir of its own (``use_demo_settings``: SQLite, media and broker under
``<var dir>/demo``, whatever database and broker are configured), and ``load_demo`` refuses a
database that holds anything real (``real_data``).
"""

from __future__ import annotations

import csv
import datetime as dt
import logging
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app import storage
from app.config import get_settings
from app.models import (
    INCLUDE_DELETED,
    HealthySubject,
    Patient,
    Recording,
    ReferenceSet,
    Status,
    Visit,
)
from app.services import analyses, reference_builds, references, scores
from worker.pipeline import synth

log = logging.getLogger(__name__)
Say = Callable[[str], None]
DEMO_SUBDIR = "demo"
# what the demo's own var dir replaces: an empty value means "derived from the var dir"
DEMO_ENV = ("BBT_VAR_DIR", "BBT_DATABASE_URL", "BBT_MEDIA_DIR", "BBT_BROKER_URL",
            "BBT_RESULT_BACKEND")  # fmt: skip


def demo_var_dir() -> Path:
    """The demo clinic's own var dir: ``demo/`` inside the configured one."""
    return (get_settings().var_dir / DEMO_SUBDIR).resolve()


def use_demo_settings() -> Path:
    """Point this process, and any worker it starts (they inherit the environment), at the demo
    clinic's own var dir: an SQLite database, media and a file broker there, never the
    configured database or broker. Returns that folder."""
    from app.db import reset_caches

    folder = demo_var_dir()
    values = dict.fromkeys(DEMO_ENV, "")
    values["BBT_VAR_DIR"] = str(folder)
    values["BBT_MEDIA_DIR"] = str(folder / "media")  # an empty Path setting would mean "."
    os.environ.update(values)
    get_settings.cache_clear()
    reset_caches()
    if "worker.celery_app" in sys.modules:  # configured at import from the old settings
        from worker.celery_app import celery_app, configure

        configure(celery_app)
    return folder


def real_data(session: Session) -> list[str]:
    """What in this database is not synthetic, e.g. ``["2 patients", "1 reference"]``; empty
    when everything in it is synthetic (or there is nothing). Deleted recordings count."""
    counts = (
        ("patients", select(func.count(Patient.id)).where(Patient.synthetic.is_(False))),
        ("healthy subjects",
         select(func.count(HealthySubject.id)).where(HealthySubject.synthetic.is_(False))),
        ("recordings", select(func.count(Recording.id)).where(Recording.synthetic.is_(False))),
        ("references",
         select(func.count(ReferenceSet.id)).where(ReferenceSet.synthetic.is_(False))),
    )  # fmt: skip
    found = []
    for name, q in counts:
        n = session.scalar(q.execution_options(**{INCLUDE_DELETED: True})) or 0
        if n:
            found.append(f"{n} {name}")
    return found


@dataclass(frozen=True)
class DemoResult:
    reference_version: str
    patients: list[str]
    recordings: int


def _manifest_rows(manifest: Path) -> list[dict[str, str]]:
    with manifest.open(newline="") as fh:
        return list(csv.DictReader(fh))


def add_synthetic_healthy(
    session: Session, *, out_dir: Path, subjects: int, seed: int, duration_s: float
) -> list[int]:
    """Synthetic healthy subjects, one analysed recording each; returns the recording ids
    (added, not committed)."""
    manifest = synth.write_synthetic_set(
        out_dir, subjects, "healthy", 0.0, seed, duration_s=duration_s, plot=False
    )
    ids: list[int] = []
    for row in _manifest_rows(manifest):
        code = f"SYN-{row['subject_id']}"
        subj = session.scalar(select(HealthySubject).where(HealthySubject.code == code))
        if subj is None:
            subj = HealthySubject(code=code, synthetic=True, notes="synthetic (bbt demo)")
            session.add(subj)
            session.flush()
        folder = manifest.parent / row["folder"]
        rec = Recording(
            healthy_subject_id=subj.id,
            hand="right",
            side="dominant",
            status=Status.done.value,
            progress=1.0,
            synthetic=True,
            artifact_dir=storage.stored_path(folder),
        )
        session.add(rec)
        analyses.store(session, recording=rec, folder=folder)
        session.flush()
        ids.append(rec.id)
    return ids


def build_and_activate(session: Session, *, recording_ids: list[int]) -> ReferenceSet:
    """Build a reference from these healthy recordings in this process, then activate it
    (not committed)."""
    ref = references.create_reference_set(
        session, recording_ids=recording_ids, user=None, synthetic=True
    )
    session.flush()
    try:
        reference_builds.build_now(session, row=ref)
    except ValueError as exc:
        raise RuntimeError(f"reference build failed: {exc}") from exc
    references.activate(session, reference=ref)
    return ref


def add_synthetic_patient(
    session: Session,
    *,
    code: str,
    condition: str,
    severities: list[float],
    out_dir: Path,
    seed: int,
    duration_s: float,
    affected_side: str = "right",
    start: dt.date | None = None,
) -> Patient:
    """A synthetic patient with one visit per severity, both hands recorded at each visit.

    The more-impaired (affected) hand gets the severity, the other hand a fifth of it. Each
    recording is scored against the active reference, if any (added, not committed).
    """

    patient = Patient(
        code=code,
        synthetic=True,
        birth_year=1958,
        sex="other",
        dominant_hand="right",
        affected_side=affected_side,
        diagnosis=f"synthetic: {condition.replace('_', ' ')}",
    )
    session.add(patient)
    session.flush()
    start = start or dt.date.today() - dt.timedelta(days=60)
    other = "left" if affected_side == "right" else "right"
    recordings: list[Recording] = []
    for k, severity in enumerate(severities):
        visit = Visit(
            patient_id=patient.id,
            date=start + dt.timedelta(days=28 * k),
            fma_ue=round(66 * (1 - severity * 0.7)),
            notes="synthetic visit",
        )
        session.add(visit)
        session.flush()
        for side, hand, sev in (("MI", affected_side, severity), ("LI", other, severity / 5)):
            folder_root = out_dir / code / f"visit{k + 1}-{side}"
            manifest = synth.write_synthetic_set(
                folder_root, 1, condition, sev, seed + 7 * k, duration_s=duration_s, plot=False
            )
            row = _manifest_rows(manifest)[0]
            rec = Recording(
                visit_id=visit.id,
                hand=hand,
                side=side,
                synthetic=True,
                block_count=round(58 * (1 - 0.8 * sev)),
                status=Status.done.value,
                progress=1.0,
                artifact_dir=storage.stored_path(manifest.parent / row["folder"]),
            )
            session.add(rec)
            analyses.store(session, recording=rec, folder=manifest.parent / row["folder"])
            session.flush()
            recordings.append(rec)
    active = scores.active_reference(session)
    if active is not None:
        for rec in recordings:
            scores.score(session, recording=rec, reference=active)
    return patient


def load_demo(
    session: Session,
    *,
    healthy_subjects: int = 8,
    duration_s: float = 40.0,
    say: Say | None = None,
) -> DemoResult:
    """The whole synthetic clinic: healthy reference (built, active) + two patients × 3 visits,
    in the caller's transaction (the caller commits; nothing is stored if any step fails).

    Raises:
        ValueError: the database holds real (non-synthetic) data, or the demo is loaded.
    """
    say = say or (lambda _m: None)
    found = real_data(session)
    if found:
        raise ValueError(
            f"this database holds a clinic's real data ({', '.join(found)}); the synthetic demo "
            "is never written into a clinic's database. `bbt demo` writes a var dir of its own "
            "and `bbt serve --demo` shows it."
        )
    out = storage.media_root() / "demo"
    if session.scalar(select(Patient.id).where(Patient.code == "SYN-P01")) is not None:
        raise ValueError("the demo clinic is already loaded (patient SYN-P01 exists)")
    say(f"writing {healthy_subjects} synthetic healthy recordings")
    ids = add_synthetic_healthy(
        session, out_dir=out / "healthy", subjects=healthy_subjects, seed=11, duration_s=duration_s
    )
    say("building the synthetic healthy reference (PCA, baseline, UMAP)")
    ref = build_and_activate(session, recording_ids=ids)
    say(f"reference {ref.version} active (B = {ref.baseline_b:.2f})")
    patients = [
        ("SYN-P01", "trunk_compensation", [0.8, 0.55, 0.3], "right"),
        ("SYN-P02", "flexed_fingers", [0.7, 0.6, 0.45], "left"),
    ]
    n = 0
    for i, (code, condition, severities, side) in enumerate(patients):
        say(f"patient {code}: {condition}, 3 visits × both hands")
        add_synthetic_patient(
            session,
            code=code,
            condition=condition,
            severities=severities,
            out_dir=out / "patients",
            seed=100 + 31 * i,
            duration_s=duration_s,
            affected_side=side,
        )
        n += 2 * len(severities)
    return DemoResult(ref.version, [c for c, *_ in patients], n)
