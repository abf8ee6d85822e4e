"""A patient with scored visits for the report tests: synthetic analyses, really scored."""

from __future__ import annotations

import csv
import datetime as dt
import json
from pathlib import Path
from typing import Any

import numpy as np

SEVERITIES = (0.6, 0.4, 0.5)  # three visits, the affected side first getting better
START = dt.date(2026, 1, 5)


def _write_noise(folder: Path, noise: dict[str, float]) -> None:
    """Add issue 14's per-angle noise to the analysis's summary.json (as the pipeline will)."""
    path = folder / "summary.json"
    summary = json.loads(path.read_text())
    summary.setdefault("filtering", {})["noise_deg"] = noise
    path.write_text(json.dumps(summary))


def seed_patient(
    db: Any,
    out_dir: Path,
    *,
    code: str = "REPORT-01",
    severities: tuple[float, ...] = SEVERITIES,
    sides: tuple[str, ...] = ("MI",),
    noise: dict[str, float] | None = None,
    **patient_fields: Any,
) -> Any:
    """A patient with one visit per severity and one synthetic analysed recording per side,
    each scored against the active reference (committed). Returns the Patient."""
    from app.models import Patient, Recording, Status, Visit
    from app.services import analyses, scores
    from app.storage import stored_path
    from worker.pipeline import synth

    fields = {"birth_year": 1960, "sex": "female", "affected_side": "right", **patient_fields}
    patient = Patient(code=code, synthetic=True, **fields)
    db.add(patient)
    db.flush()
    ref = scores.active_reference(db)
    for k, severity in enumerate(severities):
        visit = Visit(patient_id=patient.id, date=START + dt.timedelta(days=28 * k),
                      fma_ue=30 + 5 * k)  # fmt: skip
        db.add(visit)
        db.flush()
        for side in sides:
            sev = severity if side == "MI" else severity / 5
            manifest = synth.write_synthetic_set(
                out_dir / code / f"v{k}-{side}", 1, "trunk_compensation", sev, 11 + 7 * k,
                duration_s=8.0, plot=False,
            )  # fmt: skip
            with manifest.open(newline="") as fh:
                folder = manifest.parent / next(csv.DictReader(fh))["folder"]
            if noise:
                _write_noise(folder, noise)
            rec = Recording(visit_id=visit.id, hand="right" if side == "MI" else "left",
                            side=side, synthetic=True, block_count=40 + 3 * k,
                            status=Status.done.value, progress=1.0,
                            artifact_dir=stored_path(folder))  # fmt: skip
            db.add(rec)
            analyses.store(db, recording=rec, folder=folder)
            db.flush()
            if ref is not None:
                scores.score(db, recording=rec, reference=ref)
    db.commit()
    return patient


def angle_medians(folder: Path) -> np.ndarray:
    from worker.pipeline import artifacts

    t = artifacts.read_angles(folder)
    return np.nanmedian(t.values[t.valid], axis=0)
