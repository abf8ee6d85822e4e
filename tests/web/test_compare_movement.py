"""Movement measures (issue 13's movement.json and per-phase scores) on the two-visit
comparison and in the per-visit CSV, and the healthy boxes of a reference that has no
healthy-angle sample beside it (an imported ``.bbtref``). SYNTHETIC DATA throughout."""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app import report_figures
from app.config import get_settings
from app.exports import REPORT_COLUMNS
from app.models import ReferenceSet, Score
from app.services import healthy_sample
from app.services.report_movement import MEASURES, compare_rows, phase_durations
from tests.reference.old_files import without_angle_sample
from tests.web.report_seed import seed_patient
from worker.pipeline import reference
from worker.pipeline.movement import PHASES, read_movement
from worker.pipeline.reference.pca import project

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")  # UMAP's n_jobs note


def _cycle(completed: bool, **phases_s: float) -> dict[str, Any]:
    return {"completed": completed, "phases_s": phases_s}


def test_phase_durations_are_medians_over_completed_cycles() -> None:
    cycles = [
        _cycle(True, reach=0.2, grasp=0.1),
        _cycle(True, reach=0.4, grasp=0.3),
        _cycle(True, reach=0.9),
        _cycle(False, reach=5.0, grasp=5.0),  # not completed: left out
    ]
    got = phase_durations(cycles)
    assert got["reach"] == 0.4  # median of 0.2, 0.4, 0.9
    assert got["grasp"] == 0.2  # median of 0.1, 0.3
    assert got["transport"] is None and set(got) == set(PHASES)


def test_compare_rows_skip_unmeasured_and_give_the_change() -> None:
    assert compare_rows(None, None) == []
    from app.services.report_movement import MovementRow

    a = MovementRow(row=None, transports=20, cycle_s=2.5, sparc=-3.0)  # type: ignore[arg-type]
    b = MovementRow(row=None, transports=26, cycle_s=2.0, sparc=None)  # type: ignore[arg-type]
    rows = {r["key"]: r for r in compare_rows(a, b)}
    assert rows["transports"]["diff"] == 6 and rows["cycle_s"]["diff"] == -0.5
    assert rows["sparc"]["b"] is None and rows["sparc"]["diff"] is None
    assert "score_reach" not in rows  # neither visit has it
    # the CSV carries every measure, in MEASURES order, after the visit columns
    assert REPORT_COLUMNS[-len(MEASURES) :] == tuple(k for k, _, _ in MEASURES)


def _cells(html: str, row_id: str) -> list[str]:
    row = html.split(f'id="{row_id}"', 1)[1].split("</tr>", 1)[0]
    return re.findall(r"<td[^>]*>(.*?)</td>", row, re.S)


def _num(x: float, f: str = "%.2f") -> str:
    return (f % x).replace("-", "−")


def test_compare_page_and_csv_carry_the_movement_measures(
    auth: Any, client: Any, db: Any, active_reference: Any, tmp_path: Path
) -> None:
    auth.login()
    p = seed_patient(db, tmp_path, severities=(0.6, 0.3))
    v1, v2 = sorted(p.visits, key=lambda v: v.date)
    r1, r2 = v1.recordings[0], v2.recordings[0]
    # per-phase scores as a phase reference stores them (the test reference has no phases)
    for rec, base in ((r1, 1.5), (r2, 1.2)):
        score = db.query(Score).filter_by(recording_id=rec.id).one()
        score.phases = {"reason": "", "phases": {ph: {"score": base + 0.1 * j}
                                                 for j, ph in enumerate(PHASES)}}  # fmt: skip
    db.commit()
    root = get_settings().media_root
    mv1, mv2 = (read_movement(root / r.artifact_dir) for r in (r1, r2))
    assert mv1["transports"] > 0 and mv2["transports"] > 0  # the seeded analyses have cycles

    html = client.get(f"/patients/{p.id}/compare?a={v1.id}&b={v2.id}").text
    assert 'id="compare-movement-MI"' in html
    got = _cells(html, "cmp-mv-MI-transports")
    assert got[:2] == [str(mv1["transports"]), str(mv2["transports"])]
    assert got[2] == f"{mv2['transports'] - mv1['transports']:+d}".replace("-", "−")
    got = _cells(html, "cmp-mv-MI-cycle_s")
    assert got[:2] == [_num(mv1["median"]["duration_s"]), _num(mv2["median"]["duration_s"])]
    assert _cells(html, "cmp-mv-MI-sparc")[0] == _num(mv1["median"]["sparc"])
    for ph in PHASES:  # durations: the median over completed cycles, computed here by numpy
        want = [
            float(np.median([c["phases_s"][ph] for c in mv["cycles"] if c["completed"]]))
            for mv in (mv1, mv2)
        ]
        assert _cells(html, f"cmp-mv-MI-{ph}_s")[:2] == [_num(w) for w in want]
    assert _cells(html, "cmp-mv-MI-score_reach")[:3] == ["1.50", "1.20", "−0.30"]
    assert _cells(html, f"cmp-mv-MI-score_{PHASES[-1]}")[:2] == ["1.90", "1.60"]
    report = client.get(f"/patients/{p.id}/report").text  # the report's comparison too
    assert 'id="compare-movement-MI"' in report

    rows = list(csv.DictReader(io.StringIO(client.get(f"/patients/{p.id}/report.csv").text)))
    assert [int(r["recording_id"]) for r in rows] == [r1.id, r2.id]
    assert int(rows[0]["transports"]) == mv1["transports"]
    assert float(rows[1]["cycle_s"]) == pytest.approx(mv2["median"]["duration_s"])
    assert float(rows[0]["sparc"]) == pytest.approx(mv1["median"]["sparc"])
    assert float(rows[0]["score_reach"]) == pytest.approx(1.5)
    reach = np.median([c["phases_s"]["reach"] for c in mv2["cycles"] if c["completed"]])
    assert float(rows[1]["reach_s"]) == pytest.approx(reach, abs=5e-4)


def test_features_give_back_the_arm_angles_and_the_finger_components(
    synthetic_reference: Path,
) -> None:
    model = reference.load_reference(synthetic_reference)
    angles = healthy_sample.angles_from_features(model)
    assert angles.shape == (model.n_frames, 18)
    feats = np.asarray(model.healthy_features)
    n = np.asarray(model.pca_components).shape[0]
    assert np.array_equal(angles[:, 14:], feats[:, n:])  # arm and trunk: stored unchanged
    # fingers: projecting the reconstruction gives the stored components back
    again = project(angles, np.asarray(model.pca_mean), np.asarray(model.pca_components))
    assert np.allclose(again, feats, atol=1e-6)
    # the build's own sample holds the same frames' raw angles: arm percentiles agree
    sample = reference.load_healthy_angles(synthetic_reference.parent / reference.HEALTHY_ANGLES)
    if len(sample) == len(angles):
        q_sample = report_figures.percentiles(sample)
        q_feats = report_figures.percentiles(angles)
        assert np.allclose(q_sample[:, 14:], q_feats[:, 14:], atol=1e-3)


def test_a_reference_without_its_angle_sample_still_draws_healthy_boxes(
    auth: Any, client: Any, db: Any, synthetic_reference: Path, tmp_path: Path
) -> None:
    folder = tmp_path / "imported"
    folder.mkdir()
    # the .bbtref alone, as written before files carried their healthy-angle sample
    old = reference.load_reference(synthetic_reference)
    reference.save_reference(without_angle_sample(old), folder / "reference")
    ref = ReferenceSet(version="R-IMPORTED", status="active", synthetic=True,
                       artifact_path=str(folder / "reference"), baseline_b=16.0)  # fmt: skip
    db.add(ref)
    db.commit()
    boxes = healthy_sample.healthy_boxes(ref)
    assert boxes is not None and boxes.source == "features"
    model = reference.load_reference(synthetic_reference)
    assert boxes.components == np.asarray(model.pca_components).shape[0]
    ratio = float(np.sum(model.explained_variance_ratio))
    assert boxes.finger_variance == pytest.approx(ratio)

    auth.login()
    p = seed_patient(db, tmp_path / "p", severities=(0.5,))
    html = client.get(f"/patients/{p.id}/report").text
    assert '"name": "healthy"' in html  # the grey boxes are drawn
    note = html.split('id="healthy-boxes-source"', 1)[1].split("</p>", 1)[0]
    assert "R-IMPORTED carries no healthy angle sample" in note
    assert f"{boxes.components} finger principal components" in note
    assert f"{100 * ratio:.0f} %" in note and "approximate" in note


def test_a_built_reference_uses_its_sample(db: Any, active_reference: Any) -> None:
    boxes = healthy_sample.healthy_boxes(active_reference)
    assert boxes is not None and boxes.source == "sample"
