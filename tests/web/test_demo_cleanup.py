"""``bbt demo --check-clinic`` / ``--fix-clinic``: a clinic database that an older ``bbt demo``
wrote into (its synthetic reference made active, the clinic's retired; synthetic patients
beside the real one) is reported, then separated without losing a real row."""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import func, select

from app.models import HealthySubject, Patient, Recording, ReferenceSet, Score
from app.services import demo_cleanup, jobs


def _ref(db: Any, version: str, status: str, synthetic: bool, activated: int) -> ReferenceSet:
    ref = ReferenceSet(version=version, status=status, synthetic=synthetic, progress=1.0,
                       activated_at=dt.datetime(2026, 1, activated))  # fmt: skip
    db.add(ref)
    db.commit()
    return ref


def _polluted_clinic(db: Any, factory: Any) -> dict[str, Any]:
    """R001 (real) activated on the 2nd, retired when the old demo activated R002 (SYNTHETIC)
    on the 9th; one real patient scored against both; two synthetic patients; a synthetic
    healthy subject."""
    real_ref = _ref(db, "R001", "retired", False, 2)
    syn_ref = _ref(db, "R002", "active", True, 9)
    real = factory("patient", code="REAL-001", birth_year=1961, sex="female")
    rec = factory("recording", visit=factory("visit", patient=real), side="MI", status="done")
    for ref, ratio in ((real_ref, 1.4), (syn_ref, 0.39)):
        db.add(Score(recording_id=rec.id, reference_set_id=ref.id, reference_version=ref.version,
                     scorable=True, ratio=ratio))  # fmt: skip
    syn = []
    for code in ("SYN-P01", "SYN-P02"):
        p = factory("patient", code=code, synthetic=True)
        for _k in range(2):
            factory("recording", visit=factory("visit", patient=p), side="MI", synthetic=True)
        syn.append(p)
    factory("healthy", code="SYN-H01", synthetic=True)
    db.commit()
    return {"real_ref": real_ref.id, "syn_ref": syn_ref.id, "real": real.id, "rec": rec.id}


def test_find_reports_what_the_old_demo_left(db: Any, factory: Any) -> None:
    _polluted_clinic(db, factory)
    found = demo_cleanup.find(db)
    assert found.polluted and found.real == ["1 patients", "1 recordings", "1 references"]
    assert found.patients == ["SYN-P01", "SYN-P02"] and found.mixed_patients == []
    assert found.active_synthetic == "R002" and found.restore == "R001"
    assert found.subjects == ["SYN-H01"] and found.real_scored_synthetic == 1
    text = "\n".join(found.lines())
    assert "the ACTIVE reference R002 is synthetic; R001 (real) would be active again" in text
    assert "2 synthetic patients: SYN-P01, SYN-P02" in text


def test_a_clean_clinic_and_a_demo_database_are_left_alone(db: Any, factory: Any) -> None:
    factory("patient", code="REAL-9")
    found = demo_cleanup.find(db)
    assert not found.polluted and found.lines()[0].startswith("Clean: real data (1 patients)")
    db.query(Patient).delete()
    db.commit()
    factory("patient", code="SYN-P01", synthetic=True)  # the demo's own database: all synthetic
    assert not demo_cleanup.find(db).polluted
    with pytest.raises(ValueError, match="no real data"):
        demo_cleanup.fix(db, archive_dir=Path("/nonexistent"))


def test_fix_clinic_separates_the_synthetic_rows_and_keeps_every_real_one(
    web_env: dict[str, str], db: Any, factory: Any, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    from app.cli import main

    ids = _polluted_clinic(db, factory)
    queued: list[int] = []
    monkeypatch.setattr(jobs, "enqueue_rescore", lambda *, reference_set_id: queued.append(
        reference_set_id) or True)  # fmt: skip
    assert main(["demo", "--check-clinic"]) == 1  # polluted: a failing check
    out = capsys.readouterr().out
    assert "SYNTHETIC rows to separate" in out and "SYN-P01" in out
    db.expire_all()
    assert db.scalar(select(func.count(Patient.id))) == 3  # the check changed nothing

    assert main(["demo", "--fix-clinic"]) == 0
    out = capsys.readouterr().out
    assert "Retired the synthetic reference R002" in out and "R001 is active again" in out
    assert queued == [ids["real_ref"]]  # the real reference's re-score is queued
    db.expire_all()
    refs = {r.version: r for r in db.scalars(select(ReferenceSet))}
    assert refs["R001"].status == "active" and refs["R002"].status == "retired"  # kept
    # every real row is still there, the real recording's scores included
    assert [p.code for p in db.scalars(select(Patient))] == ["REAL-001"]
    assert db.scalar(select(func.count(Score.id)).where(Score.recording_id == ids["rec"])) == 2
    assert db.get(Recording, ids["rec"]) is not None
    assert db.scalar(select(func.count(HealthySubject.id))) == 1  # kept, builds leave it out
    # the synthetic patients are in the archive, with all their rows
    archive = Path(out.split("every row of theirs is in ")[1].split()[0].rstrip("."))
    demo_dir = Path(web_env["BBT_VAR_DIR"]).resolve() / "demo"
    assert archive.parent == demo_dir and archive.is_file()
    data = json.loads(archive.read_text())
    assert sorted(p["code"] for p in data["patients"]) == ["SYN-P01", "SYN-P02"]
    assert len(data["visits"]) == 4 and len(data["recordings"]) == 4
    assert all(r["synthetic"] for r in data["recordings"])
    assert db.scalar(select(func.count(Recording.id)).where(Recording.synthetic.is_(True))) == 0

    assert main(["demo", "--check-clinic"]) == 0  # clean now; what is kept is still named
    out = capsys.readouterr().out
    assert "no synthetic patients and no synthetic active reference" in out and "R002" in out


def test_a_synthetic_patient_with_a_real_recording_is_not_moved(db: Any, factory: Any) -> None:
    factory("patient", code="REAL-1")
    mixed = factory("patient", code="SYN-MIX", synthetic=True)
    factory("recording", visit=factory("visit", patient=mixed), synthetic=False)
    found = demo_cleanup.find(db)
    assert found.mixed_patients == ["SYN-MIX"] and found.patients == []
