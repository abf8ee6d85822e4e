"""Per-phase deviation scores end to end (issue 13), on SQLite without a broker: a reference
built from healthy recordings' movement phases scores patient recordings per phase, the
recording page shows the five phases with their numbers, a reference built without phases
gives the reason, and the report shows cycle time, smoothness and per-phase scores per visit.
SYNTHETIC DATA throughout (``bbt synth``)."""

from __future__ import annotations

import re
from typing import Any

import numpy as np
import pytest

from app.config import get_settings
from app.models import Recording, Score
from app.services import demo, scores
from app.services.reference_cache import load_reference
from worker.pipeline import artifacts, reference, scoring
from worker.pipeline.movement import PHASES, read_movement

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")  # UMAP's n_jobs note


def _phase_reference(db: Any) -> Any:
    """4 synthetic healthy subjects (20 s each, with movement.json), built and activated
    through the app's own build path (``reference_builds``)."""
    out = get_settings().media_root / "analyses" / "healthy"
    ids = demo.add_synthetic_healthy(db, out_dir=out, subjects=4, seed=5, duration_s=20.0)
    ref = demo.build_and_activate(db, recording_ids=ids)
    db.commit()
    return ref


def _patient(db: Any, severities: list[float]) -> Any:
    out = get_settings().media_root / "analyses" / "patients"
    patient = demo.add_synthetic_patient(
        db, code="SYN-P1", condition="jerky_movement", severities=severities, out_dir=out,
        seed=41, duration_s=15.0,
    )  # fmt: skip
    db.commit()
    return patient


def _brute_force_phase_score(folder: Any, ref: Any, phase: str) -> float:
    """D_p / B_p by hand: mean distance of the recording's phase frames to their k nearest
    healthy frames of the same phase, over the mean leave-subject-out distance of those."""
    code = reference.PHASE_CODES[phase]
    table = artifacts.read_angles(folder)
    ok = np.asarray(table.valid) & np.isfinite(table.values).all(axis=1)
    labels = reference.read_phase_labels(folder, table.times_s)
    assert labels is not None
    mine = scoring.features(table.values[ok], ref)[labels[ok] == code]
    healthy = ref.healthy_features[ref.healthy_phase == code]
    d = np.sqrt(((mine[:, None, :] - healthy[None, :, :]) ** 2).sum(axis=2))
    D = np.sort(d, axis=1)[:, : ref.params.k].mean()
    dist = ref.healthy_phase_distance[ref.healthy_phase == code]
    return float(D / dist[np.isfinite(dist)].mean())


def _cell(html: str, row_id: str) -> list[str]:
    row = html.split(f'id="{row_id}"', 1)[1].split("</tr>", 1)[0]
    return re.findall(r"<td[^>]*>(.*?)</td>", row, re.S)


def test_phase_reference_scores_each_phase_and_the_page_and_report_show_them(
    db: Any, auth: Any, client: Any
) -> None:
    ref_row = _phase_reference(db)
    ref = load_reference(ref_row.artifact_path)
    assert ref.has_phases and ref.filtering_params() is not None
    patient = _patient(db, [0.0, 0.8])
    recs = sorted((r for v in patient.visits for r in v.recordings), key=lambda r: r.id)
    assert len(recs) == 4
    rec = recs[0]  # visit 1, MI, severity 0
    row = db.query(Score).filter_by(recording_id=rec.id).one()
    folder = get_settings().media_root / rec.artifact_dir
    assert row.phases is not None and row.phases["reason"] == ""
    assert list(row.phases["phases"]) == list(PHASES)
    for phase in PHASES:
        got = row.phases["phases"][phase]
        assert got["reason"] == "" and got["frames_used"] >= ref.params.min_valid_frames
        assert got["score"] == pytest.approx(_brute_force_phase_score(folder, ref, phase), 1e-3)
        assert got["healthy_band"]["min"] <= got["healthy_band"]["median"]
    # the overall score keeps its definition: the same number without any phases
    plain = scoring.score_recording(artifacts.read_angles(folder), ref)
    assert row.ratio == pytest.approx(plain.score, 1e-9)

    auth.login()
    html = client.get(f"/recordings/{rec.id}").text
    assert 'id="phase-scores"' in html and "<caption>Deviation score within each" in html
    for phase in PHASES:
        p = row.phases["phases"][phase]
        cells = _cell(html, f"phase-{phase}")
        band = p["healthy_band"]
        assert cells[0] == f"{p['score']:.2f}"
        assert cells[1] == f"{p['percentile']:.0f} %"
        assert cells[2] == f"{band['min']:.2f}–{band['max']:.2f} ({band['median']:.2f})"
    assert f'<th scope="row">{PHASES[1]}</th>' in html

    report = client.get(f"/patients/{patient.id}/report").text
    assert 'id="movement-table"' in report and 'id="movement-empty"' not in report
    bands = ref.summary()["phases"]
    sparc = {}
    root = get_settings().media_root
    for r in recs:
        mv = read_movement(root / r.artifact_dir)
        cells = _cell(report, f"mv-row-{r.id}")
        assert cells[0].startswith(str(mv["transports"]))
        assert cells[1] == str(r.block_count)
        assert cells[2] == f"{mv['median']['duration_s']:.2f}"
        assert cells[3] == f"{mv['median']['sparc']:.2f}".replace("-", "−")
        stored = db.query(Score).filter_by(recording_id=r.id).one().phases["phases"]
        assert cells[4:] == [f"{stored[p]['score']:.2f}" for p in PHASES]
        sparc[(r.visit.date, r.side)] = mv["median"]["sparc"]
    # the jerky visit (severity 0.8 on the MI side) is less smooth than the first one
    (d1, d2) = sorted({d for d, _ in sparc})
    assert sparc[(d2, "MI")] < sparc[(d1, "MI")]
    foot = _cell(report, "mv-healthy")
    for j, phase in enumerate(PHASES):
        h = bands[phase]["healthy_scores"]
        assert foot[4 + j] == f"{h['min']:.2f} to {h['max']:.2f} (median {h['median']:.2f})"
    # the healthy cycle-time range: the reference members' own median cycle times
    members = db.query(Recording).filter(Recording.healthy_subject_id.is_not(None)).all()
    cycle = sorted(read_movement(root / m.artifact_dir)["median"]["duration_s"] for m in members)
    assert len(cycle) == 4
    mid = (cycle[1] + cycle[2]) / 2
    assert foot[2] == f"{cycle[0]:.2f} to {cycle[-1]:.2f} (median {mid:.2f})"
    for plot in ("cycle-plot", "sparc-plot", "phase-plot"):
        assert f'id="{plot}-alt"' in report
    assert "Healthy range per phase: reach" in report


def test_a_reference_without_phases_gives_the_reason(
    db: Any, auth: Any, client: Any, active_reference: Any
) -> None:
    patient = _patient(db, [0.0])
    rec = patient.visits[0].recordings[0]
    row = db.query(Score).filter_by(recording_id=rec.id).one()
    assert row.scorable and row.ratio is not None
    assert "built before movement phases existed" in row.phases["reason"]
    assert all(p["score"] is None for p in row.phases["phases"].values())
    auth.login()
    html = client.get(f"/recordings/{rec.id}").text
    assert 'id="phase-scores"' not in html
    reason = html.split('id="phase-scores-reason">', 1)[1].split("</p>", 1)[0]
    assert "R-SYN-TEST was built before movement phases existed" in reason
    report = client.get(f"/patients/{patient.id}/report").text
    assert "built before movement phases existed" in _cell(report, f"mv-row-{rec.id}")[4]
    # a score stored before the column existed says so too
    row.phases = None
    db.commit()
    html = client.get(f"/recordings/{rec.id}").text
    assert "computed before per-phase scores existed" in html


def test_no_movement_analysis_gives_an_empty_report_section(
    db: Any, auth: Any, client: Any, factory: Any
) -> None:
    rec = factory("recording", status="done")
    assert isinstance(rec, Recording)
    auth.login()
    report = client.get(f"/patients/{rec.visit.patient_id}/report").text
    assert 'id="movement-empty"' in report and 'id="movement-table"' not in report
    assert scores.active_reference(db) is None


def test_the_cli_build_reads_phases_and_common_filter_settings(tmp_path: Any) -> None:
    """``bbt reference build`` hands build_reference each member's phase labels (from its
    movement.json) and the filter settings all members share; members filtered differently
    are refused."""
    import json

    from app.commands.reference import read_members
    from worker.pipeline import synth
    from worker.pipeline.errors import ReferenceBuildError
    from worker.pipeline.filtering import UNFILTERED, settings_of

    manifest = synth.write_synthetic_set(tmp_path, 2, "healthy", 0.0, 3, duration_s=6.0,
                                         plot=False)  # fmt: skip
    members, filtering, phases = read_members(manifest)
    assert len(members) == len(phases) == 2
    folders = sorted(p.parent for p in tmp_path.rglob("movement.json"))
    assert len(folders) == 2
    assert filtering == settings_of(artifacts.read_summary(folders[0])) != UNFILTERED
    for (_, table), labels in zip(members, phases, strict=True):
        assert labels is not None and labels.shape == (len(table.times_s),)
        assert set(np.unique(labels)) <= {-1, *reference.PHASE_CODES.values()}
        assert (labels >= 0).mean() > 0.5  # healthy cycles fill most of the recording
    # one member's movement.json gone: it gets no labels, the other keeps its own
    (folders[1] / "movement.json").unlink()
    _, _, phases = read_members(manifest)
    assert sum(p is None for p in phases) == 1
    # one member analysed before filtering existed: refused, with the reason
    summary = json.loads((folders[0] / "summary.json").read_text())
    del summary["filtering"]
    (folders[0] / "summary.json").write_text(json.dumps(summary))
    with pytest.raises(ReferenceBuildError, match="different filter settings"):
        read_members(manifest)
