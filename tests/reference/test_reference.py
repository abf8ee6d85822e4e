"""Reference build: leave-subject-out baseline, validation, the immutable hash-checked file."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from tests.reference.conftest import members
from worker.pipeline import reference, scoring
from worker.pipeline.artifacts import AngleTable
from worker.pipeline.errors import InvalidReferenceError, ReferenceBuildError
from worker.pipeline.reference import MemberRecording, ReferenceParams


def _brute_force_lso(features: np.ndarray, subject: np.ndarray, k: int) -> np.ndarray:
    d = np.linalg.norm(features[:, None] - features[None], axis=-1)
    d[subject[:, None] == subject[None]] = np.inf  # never a frame of one's own subject
    return np.sort(d, axis=1)[:, :k].mean(axis=1)


def test_leave_subject_out_matches_brute_force_on_clustered_subjects() -> None:
    rng = np.random.default_rng(0)
    n_subj, per = 9, 40
    centres = rng.normal(0, 5, (n_subj, 3))
    subject = np.repeat(np.arange(n_subj), per)
    feats = centres[subject] + rng.normal(0, 0.3, (n_subj * per, 3))  # tight own clusters
    got = reference.leave_subject_out_distances(feats, subject, k=15)
    np.testing.assert_allclose(got, _brute_force_lso(feats, subject, 15))
    # Letting a frame's own subject in would make B about the within-cluster spread (~0.5).
    assert got.mean() > 3.0


def test_reference_baseline_excludes_the_frames_own_subject(ref) -> None:
    feats, subj = ref.healthy_features, ref.healthy_subject
    rows = np.random.default_rng(1).choice(len(feats), 300, replace=False)
    d = np.linalg.norm(feats[rows, None] - feats[None], axis=-1)
    d[subj[rows, None] == subj[None]] = np.inf
    expect = np.sort(d, axis=1)[:, : ref.params.k].mean(axis=1)
    np.testing.assert_allclose(ref.healthy_frame_distance[rows], expect)
    own, _ = ref.knn_index().kneighbors(feats[rows], ref.params.k)
    assert expect.mean() > 1.2 * own.mean(axis=1).mean()  # the leak would shrink B


def test_reference_contents(ref) -> None:
    assert pytest.approx(ref.healthy_frame_distance.mean()) == ref.B
    assert ref.n_frames == len(ref.healthy_subject) == len(ref.healthy_recording)
    assert len(ref.subjects) == len(ref.members) == 12
    assert ref.healthy_umap.shape == (ref.umap_fit_rows.size, 2)
    assert ref.healthy_umap_subject.shape == (ref.umap_fit_rows.size,)
    assert ref.synthetic and ref.software_version and len(ref.content_hash) == 64
    assert ref.pca_components.shape == (9, 14)
    np.testing.assert_allclose(ref.pca_components @ ref.pca_components.T, np.eye(9), atol=1e-9)
    with pytest.raises(ValueError):
        ref.healthy_features[0, 0] = 1.0  # read-only
    summary = ref.summary()
    assert json.loads(json.dumps(summary)) == summary and summary["frames"] == ref.n_frames
    scores = ref.member_scores()
    assert [s["recording_id"] for s in scores] == [m.recording_id for m in ref.members]
    assert sum(s["frames"] for s in scores) == ref.n_frames


def test_build_refuses_a_single_subject() -> None:
    one = members(7, 2, seconds=3.0)
    same = [(MemberRecording("only", m.recording_id), t) for m, t in one]
    with pytest.raises(ReferenceBuildError, match="2 subjects"):
        reference.build_reference(same)


def test_build_refuses_duplicate_recordings() -> None:
    m = members(7, 2, seconds=3.0)
    with pytest.raises(ReferenceBuildError, match="twice"):
        reference.build_reference([m[0], m[1], m[0]])


def test_build_leaves_out_recordings_with_too_few_valid_frames() -> None:
    m = members(8, 3, seconds=4.0)
    bad_member, t = m[2]
    bad = (bad_member, AngleTable(t.times_s, t.values, np.zeros_like(t.valid)))
    ref = reference.build_reference(
        [m[0], m[1], bad], ReferenceParams(umap_neighbors=5), version="small"
    )
    assert [x.recording_id for x in ref.members] == [m[0][0].recording_id, m[1][0].recording_id]
    assert ref.excluded[0][0] == bad_member.recording_id and "0 valid" in ref.excluded[0][1]


def test_params_are_stored_and_used() -> None:
    m = members(8, 3, seconds=4.0)
    params = ReferenceParams(k=5, n_components=4, umap_neighbors=8, seed=3)
    ref = reference.build_reference(m, params)
    assert ref.params == params and ref.pca_components.shape == (4, 14)
    assert scoring.features(m[0][1].values, ref).shape == (88, 8)
    with pytest.raises(ValueError):
        ReferenceParams(n_components=15)


def test_save_load_round_trip_gives_identical_scores(ref, tmp_path) -> None:
    path = tmp_path / "v1.bbtref"
    reference.save_reference(ref, path)
    back = reference.load_reference(path)
    assert back.content_hash == ref.content_hash and back.version == ref.version
    assert back.members == ref.members and back.params == ref.params and back.B == ref.B
    np.testing.assert_array_equal(back.healthy_umap, ref.healthy_umap)
    table = members(200, 1, seconds=5.0)[0][1]
    a, b = scoring.score_recording(table, ref), scoring.score_recording(table, back)
    assert a.as_dict() == b.as_dict()
    np.testing.assert_array_equal(a.umap, b.umap)
    with pytest.raises(InvalidReferenceError, match="immutable"):
        reference.save_reference(ref, path)


def _rewrite(src, dst, edit) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item.filename, edit(item.filename, zin.read(item.filename)))


def test_load_refuses_tampered_arrays(ref, tmp_path) -> None:
    path = tmp_path / "v1.bbtref"
    reference.save_reference(ref, path)
    import io

    def edit(name: str, data: bytes) -> bytes:
        if name != "healthy_features.npy":
            return data
        a = np.load(io.BytesIO(data))
        a[0, 0] += 0.001
        buf = io.BytesIO()
        np.save(buf, a)
        return buf.getvalue()

    _rewrite(path, tmp_path / "tampered.bbtref", edit)
    with pytest.raises(InvalidReferenceError, match="content hash"):
        reference.load_reference(tmp_path / "tampered.bbtref")


def test_load_refuses_tampered_metadata(ref, tmp_path) -> None:
    path = tmp_path / "v1.bbtref"
    reference.save_reference(ref, path)

    def edit(name: str, data: bytes) -> bytes:
        if name != "meta.json":
            return data
        meta = json.loads(data)
        meta["B"] = meta["B"] * 0.5  # someone "improves" every score
        return json.dumps(meta).encode()

    _rewrite(path, tmp_path / "edited.bbtref", edit)
    with pytest.raises(InvalidReferenceError, match="content hash"):
        reference.load_reference(tmp_path / "edited.bbtref")


def test_load_refuses_corrupted_and_foreign_files(ref, tmp_path) -> None:
    path = tmp_path / "v1.bbtref"
    reference.save_reference(ref, path)
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    (tmp_path / "flipped.bbtref").write_bytes(bytes(raw))
    (tmp_path / "truncated.bbtref").write_bytes(path.read_bytes()[:1000])
    (tmp_path / "text.bbtref").write_text("hello")
    with zipfile.ZipFile(tmp_path / "other.zip", "w") as zf:
        zf.writestr("meta.json", json.dumps({"format": "something-else"}))
    for name in ("flipped.bbtref", "truncated.bbtref", "text.bbtref", "other.zip"):
        with pytest.raises(InvalidReferenceError):
            reference.load_reference(tmp_path / name)
    with pytest.raises(FileNotFoundError):
        reference.load_reference(tmp_path / "missing.bbtref")


def test_leave_subject_out_groups_by_subject_not_by_recording() -> None:
    from worker.pipeline import synth

    recs = [synth.synthetic_recording(21, i, duration_s=4.0) for i in range(4)]
    recs.append(synth.synthetic_recording(21, 0, duration_s=4.0, take=1))  # subject 0 again
    pairs = [(MemberRecording(r.subject.subject_id, r.recording_id, True), r.table()) for r in recs]
    ref = reference.build_reference(pairs, ReferenceParams(umap_neighbors=5))
    assert len(ref.members) == 5 and len(ref.subjects) == 4
    expect = _brute_force_lso(ref.healthy_features, ref.healthy_subject, ref.params.k)
    np.testing.assert_allclose(ref.healthy_frame_distance, expect)
    by_recording = _brute_force_lso(ref.healthy_features, ref.healthy_recording, ref.params.k)
    take0 = ref.healthy_recording == 0
    assert (by_recording[take0] < expect[take0]).mean() > 0.9  # the other take would leak


def test_build_is_deterministic() -> None:
    m = members(8, 3, seconds=4.0)
    a, b = (reference.build_reference(m, ReferenceParams(umap_neighbors=8)) for _ in range(2))
    np.testing.assert_array_equal(a.healthy_umap, b.healthy_umap)
    np.testing.assert_array_equal(a.healthy_features, b.healthy_features)
    assert a.B == b.B


def test_healthy_angles_round_trip_and_subsample(tmp_path) -> None:
    tables = [t for _, t in members(8, 3, seconds=4.0)]
    path = tmp_path / reference.HEALTHY_ANGLES
    reference.save_healthy_angles(path, tables, max_frames=100)
    back = reference.load_healthy_angles(path)
    valid = np.concatenate([t.values[t.valid] for t in tables])
    assert back.shape == (100, 18) and back.dtype == np.float32
    rows = {tuple(r) for r in valid.astype(np.float32)}
    assert all(tuple(r) in rows for r in back)  # a subsample of the valid frames
    all_path = tmp_path / "all.npz"
    reference.save_healthy_angles(all_path, tables)
    np.testing.assert_array_equal(reference.load_healthy_angles(all_path), valid.astype(np.float32))


def test_load_healthy_angles_refuses_other_files(tmp_path) -> None:
    np.savez(tmp_path / "other.npz", something=np.zeros(3))
    np.savez(tmp_path / "shape.npz", values=np.zeros((4, 3)))
    (tmp_path / "text.npz").write_text("hello")
    for name in ("other.npz", "shape.npz", "text.npz"):
        with pytest.raises(InvalidReferenceError):
            reference.load_healthy_angles(tmp_path / name)
    with pytest.raises(FileNotFoundError):
        reference.load_healthy_angles(tmp_path / "missing.npz")
