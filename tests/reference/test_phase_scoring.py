"""Per-phase deviation scores (issue 13): phase labels in the reference, D_p / B_p per phase,
the overall score unchanged. Known answers on synthetic recordings (SYNTHETIC DATA)."""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import replace

import numpy as np
import pytest

from tests.reference.conftest import SECONDS, TEST_SEED, labels_of
from tests.reference.old_files import without_member
from worker.pipeline import reference, scoring, synth
from worker.pipeline.artifacts import AngleTable
from worker.pipeline.errors import InvalidReferenceError
from worker.pipeline.movement import PHASES
from worker.pipeline.reference import Reference, ReferenceParams, fileformat

GRASP = reference.PHASE_CODES["grasp"]
TRUNK = 17  # ANGLE_NAMES column of the trunk lean


def _without_phases(ref: Reference) -> Reference:
    """``ref`` as a reference written before phases existed: no phase arrays in the file."""
    old = replace(ref, healthy_phase=None, healthy_phase_distance=None)
    meta = fileformat._ref_metadata(old)
    arrays = {n: getattr(old, n) for n in fileformat.ARRAYS}
    return fileformat.assemble(meta, arrays, fileformat.content_hash(meta, arrays))


def _held_out(index: int, condition: str = "healthy", severity: float = 0.0):
    rec = synth.synthetic_recording(TEST_SEED, index, condition, severity, duration_s=SECONDS)
    return rec, labels_of(rec)


def _lso(features: np.ndarray, subject: np.ndarray, k: int) -> np.ndarray:
    d = np.linalg.norm(features[:, None] - features[None], axis=-1)
    d[subject[:, None] == subject[None]] = np.inf
    return np.sort(d, axis=1)[:, :k].mean(axis=1)


def test_the_reference_stores_each_healthy_frames_phase(ref: Reference, healthy_phases) -> None:
    assert ref.has_phases and ref.healthy_phase.dtype == np.int8
    assert ref.healthy_phase.shape == ref.healthy_phase_distance.shape == (ref.n_frames,)
    for i, labels in enumerate(healthy_phases):  # the member's own labels, at its valid frames
        rows = ref.healthy_recording == i
        np.testing.assert_array_equal(
            ref.healthy_phase[rows], labels[ref.healthy_frame_index[rows]]
        )
    # B_p is the leave-subject-out distance restricted to the phase (brute force on grasp).
    rows = ref.phase_rows(GRASP)
    expect = _lso(ref.healthy_features[rows], ref.healthy_subject[rows], ref.params.k)
    np.testing.assert_allclose(ref.healthy_phase_distance[rows], expect)
    assert np.isnan(ref.healthy_phase_distance[ref.healthy_phase == -1]).all()
    base = ref.phase_baselines()
    assert list(base) == list(PHASES)
    assert pytest.approx(expect.mean()) == base["grasp"].B
    for b in base.values():
        assert b.subjects == 12 and b.frames > 300 and 0.9 < np.median(b.healthy_scores) < 1.1
    summary = ref.summary()
    assert json.loads(json.dumps(summary)) == summary and summary["phases"]["grasp"]["frames"]


def test_phase_labels_are_saved_and_covered_by_the_hash(ref: Reference, tmp_path) -> None:
    path = tmp_path / "v1.bbtref"
    reference.save_reference(ref, path)
    back = reference.load_reference(path)
    assert back.content_hash == ref.content_hash
    np.testing.assert_array_equal(back.healthy_phase, ref.healthy_phase)
    np.testing.assert_array_equal(back.healthy_phase_distance, ref.healthy_phase_distance)
    # Dropping the labels from the file is an edit the hash catches.
    cut = without_member(path, "healthy_phase.npy", tmp_path / "cut.bbtref")
    with pytest.raises(InvalidReferenceError, match="content hash"):
        reference.load_reference(cut)


def test_an_old_reference_without_phases_loads_and_says_why(ref: Reference, tmp_path) -> None:
    old = _without_phases(ref)
    path = tmp_path / "old.bbtref"
    reference.save_reference(old, path)
    with zipfile.ZipFile(path) as zf:  # the layout written before phases existed
        names = ["meta.json", *(f"{n}.npy" for n in fileformat.ARRAYS)]
        assert sorted(zf.namelist()) == sorted(names)
        meta = json.loads(zf.read("meta.json"))
        arrays = {n: np.load(io.BytesIO(zf.read(f"{n}.npy"))) for n in fileformat.ARRAYS}
    assert meta.pop("content_hash") == fileformat.content_hash(meta, arrays)
    back = reference.load_reference(path)
    assert not back.has_phases and back.summary()["phases"] is None
    rec, labels = _held_out(0)
    res = scoring.score_recording(rec.table(), back, phases=labels)
    assert res.scorable and "built before movement phases existed" in res.phases_reason
    assert set(res.phases) == set(PHASES)
    assert all(p["score"] is None and p["reason"] == res.phases_reason for p in res.phases.values())


def test_the_overall_score_is_the_same_with_and_without_phases(ref: Reference) -> None:
    rec, labels = _held_out(2)
    table = rec.table()
    plain = scoring.score_recording(table, _without_phases(ref))
    phased = scoring.score_recording(table, ref, phases=labels)
    unlabelled = scoring.score_recording(table, ref)
    overall = (plain.score, plain.D, plain.B, plain.percentile)
    for r in (phased, unlabelled):
        assert (r.score, r.D, r.B, r.percentile) == overall
        np.testing.assert_array_equal(r.frame_distance, plain.frame_distance)
    assert phased.phases_reason == "" and phased.phases["grasp"]["score"] is not None
    assert "no movement analysis" in unlabelled.phases_reason
    # Building with labels changes nothing of the overall reference either.
    recs = [synth.synthetic_recording(31, i, duration_s=5.0) for i in range(3)]
    pairs = [(reference.MemberRecording(r.subject.subject_id, r.recording_id), r.table())
             for r in recs]  # fmt: skip
    params = ReferenceParams(umap_neighbors=5)
    a = reference.build_reference(pairs, params, version="v")
    labels = [labels_of(recs[0]), None, labels_of(recs[2])]  # member 1: no movement.json
    b = reference.build_reference(pairs, params, version="v", phases=labels)
    assert not a.has_phases and b.has_phases and a.B == b.B
    for name in ("healthy_features", "healthy_frame_distance", "healthy_scores", "healthy_umap"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert (b.healthy_phase[b.healthy_recording == 1] == -1).all()  # "none" labels


@pytest.mark.parametrize("index", range(8))
def test_held_out_healthy_subjects_score_about_one_in_every_phase(
    ref: Reference, index: int
) -> None:
    rec, labels = _held_out(index)
    res = scoring.score_recording(rec.table(), ref, phases=labels)
    for name, p in res.phases.items():
        assert p["reason"] == "" and 0.7 <= p["score"] <= 1.35, (name, p)
        assert p["score"] == pytest.approx(p["D"] / p["B"], abs=1e-3)
        assert p["frames_used"] == int((labels[res.frame_index] == PHASES.index(name)).sum())
        assert 0.0 <= p["percentile"] <= 100.0 and p["healthy_band"]["min"] < 1.0


def test_a_posture_change_during_the_grasp_only_raises_the_grasp_score(ref: Reference) -> None:
    rec, labels = _held_out(0)
    t = rec.table()
    healthy = scoring.score_recording(t, ref, phases=labels)
    leaning = t.values.copy()
    leaning[labels == GRASP, TRUNK] += 25.0  # the trunk leans 25° more while grasping only
    res = scoring.score_recording(AngleTable(t.times_s, leaning, t.valid), ref, phases=labels)
    grasp, transport = res.phases["grasp"]["score"], res.phases["transport"]["score"]
    assert grasp > 1.3 and grasp - healthy.phases["grasp"]["score"] > 0.4
    for name in ("reach", "transport", "release", "return"):  # their frames are untouched
        assert res.phases[name]["score"] == healthy.phases[name]["score"]
    assert grasp > 1.3 * transport
    # The overall score dilutes it: grasp frames are a small share of all frames.
    assert res.score - healthy.score < 0.5 * (grasp - healthy.phases["grasp"]["score"])
    # A posture change throughout (trunk compensation) raises every phase.
    rec, labels = _held_out(0, "trunk_compensation", 1.0)
    every = scoring.score_recording(rec.table(), ref, phases=labels)
    assert all(p["score"] > 1.5 for p in every.phases.values()), every.phases


def test_score_folder_reads_the_phases_from_movement_json(ref: Reference, tmp_path) -> None:
    from worker.pipeline.artifacts import read_angles

    rec, labels = _held_out(1)
    folder = synth.write_recording(rec, tmp_path / "rec", plot=False)
    read = reference.read_phase_labels(folder, read_angles(folder).times_s)
    assert read is not None and (read == labels).mean() > 0.99  # movement.json rounds to ms
    res = scoring.score_folder(folder, ref)
    want = scoring.score_recording(read_angles(folder), ref, phases=read)
    assert res.as_dict() == want.as_dict() and res.phases_reason == ""
    # The synthetic summary names its filter settings: angles.csv is scored as it is.
    assert res.score == pytest.approx(scoring.score_recording(rec.table(), ref).score, rel=1e-5)
    out = json.loads(json.dumps(res.as_dict(), allow_nan=False))
    assert set(out["phases"]) == set(PHASES) and out["phases"]["grasp"]["B"] > 0
    (folder / "movement.json").unlink()
    bare = scoring.score_folder(folder, ref)
    assert bare.score == res.score and "no movement analysis" in bare.phases_reason


def test_too_few_frames_give_reasons_not_numbers(ref: Reference) -> None:
    rec, labels = _held_out(3, severity=0.0)
    t = rec.table()
    few = t.valid.copy()
    few[np.flatnonzero(labels == GRASP)[5:]] = False  # 5 grasp frames left
    res = scoring.score_recording(AngleTable(t.times_s, t.values, few), ref, phases=labels)
    assert res.scorable and res.phases["grasp"]["score"] is None
    assert "Only 5 tracked grasp frames" in res.phases["grasp"]["reason"]
    assert res.phases["transport"]["score"] is not None
    none = scoring.score_recording(AngleTable(t.times_s, t.values, t.valid & False), ref)
    assert not none.scorable and none.phases_reason.startswith("Not available: Only 0")
    nothing = scoring.score_recording(t, ref, phases=np.full(len(labels), -1, np.int8))
    assert "no transfer cycle" in nothing.phases_reason
