"""Known answers for the deviation score against a synthetic healthy reference."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.reference.conftest import SECONDS, TEST_SEED
from worker.pipeline import embedding, scoring, synth
from worker.pipeline.artifacts import AngleTable
from worker.pipeline.reference import Reference

POSTURE_CONDITIONS = [n for n, c in synth.CONDITIONS.items() if c.changes_posture]


def _score(ref: Reference, index: int, condition: str = "healthy", severity: float = 0.0):
    rec = synth.synthetic_recording(TEST_SEED, index, condition, severity, duration_s=SECONDS)
    return scoring.score_recording(rec.table(), ref)


def test_features_are_9_pcs_plus_4_arm_angles(ref: Reference) -> None:
    values = np.random.default_rng(0).uniform(0, 90, (7, 18))
    f = scoring.features(values, ref)
    assert f.shape == (7, 13)
    np.testing.assert_allclose(f[:, 9:], values[:, 14:])  # arm angles unscaled, degrees
    np.testing.assert_allclose(f[:, :9], (values[:, :14] - ref.pca_mean) @ ref.pca_components.T)
    assert ref.explained_variance.shape == ref.explained_variance_ratio.shape == (9,)
    assert ref.explained_variance_ratio.sum() > 0.9  # as in the paper
    with pytest.raises(ValueError, match=r"\(T, 18\)"):
        scoring.features(values[:, :14], ref)


@pytest.mark.parametrize("index", range(10))
def test_held_out_healthy_subjects_score_about_one(ref: Reference, index: int) -> None:
    res = _score(ref, index)
    assert res.scorable and res.reason == ""
    assert 0.8 <= res.score <= 1.25
    assert pytest.approx(res.score * ref.B) == res.D
    assert 0.0 <= res.percentile <= 100.0
    assert res.reference_version == "test-ref"
    assert res.umap.shape == (res.frames_used, 2) and np.isfinite(res.umap).all()
    assert res.frame_index.shape == (res.frames_used,)


def test_healthy_scores_of_the_reference_itself_centre_on_one(ref: Reference) -> None:
    assert ref.healthy_scores.shape == (len(ref.members),)
    assert 0.85 < np.median(ref.healthy_scores) < 1.15
    frames = np.bincount(ref.healthy_recording)
    assert np.average(ref.healthy_scores, weights=frames) == pytest.approx(1.0)


@pytest.mark.parametrize("condition", POSTURE_CONDITIONS)
def test_impaired_scores_exceed_healthy_and_rise_with_severity(
    ref: Reference, condition: str
) -> None:
    scores = [_score(ref, 0, condition, s).score for s in (0.3, 0.6, 1.0)]
    assert scores[0] < scores[1] < scores[2]
    assert scores[2] > 1.3
    assert scores[1] > _score(ref, 0).score
    assert _score(ref, 0, condition, 1.0).percentile == 100.0


def test_slower_cycles_alone_are_not_a_posture_deviation(ref: Reference) -> None:
    # The score is frame-wise on purpose (paper §3.2): the BBT count measures speed.
    assert _score(ref, 1, "slow_cycles", 1.0).score < 1.25


def _umap_purity(a: np.ndarray, b: np.ndarray, k: int = 10) -> float:
    """Share of each point's k nearest UMAP neighbours (among a ∪ b) from its own set."""
    pts = np.concatenate([a, b])
    label = np.r_[np.zeros(len(a)), np.ones(len(b))]
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    nearest = np.argsort(d, axis=1)[:, :k]
    return float((label[nearest] == label[:, None]).mean())


@pytest.mark.parametrize(
    "pair",
    [("reduced_elbow_extension", "flexed_fingers"), ("trunk_compensation", "wrist_flexion")],
)
def test_equal_severity_variants_occupy_different_umap_regions(ref: Reference, pair) -> None:
    # The paper's "same BBT score, different posture": two compensations, one severity.
    a, b = (_score(ref, 2, c, 1.0) for c in pair)
    assert a.score > 1.3 and b.score > 1.3
    purity = _umap_purity(a.umap, b.umap)
    assert purity > 0.85
    # Control: two healthy recordings of that same person overlap.
    again = synth.synthetic_recording(TEST_SEED, 2, duration_s=SECONDS, take=1)
    control = _umap_purity(_score(ref, 2).umap, scoring.score_recording(again.table(), ref).umap)
    assert control < 0.65  # ~0.5: indistinguishable


def test_umap_places_training_frames_where_they_were_fitted(ref: Reference) -> None:
    rows = ref.umap_fit_rows[::25]
    placed = embedding.transform(
        ref.healthy_features[rows],
        train_embedding=ref.healthy_umap,
        index=ref.umap_index(),
        ab=ref.umap_ab,
        n_neighbors=ref.params.umap_neighbors,
        seed=ref.params.seed,
    )
    fitted = ref.healthy_umap[::25]
    extent = np.ptp(ref.healthy_umap, axis=0).max()
    assert np.median(np.linalg.norm(placed - fitted, axis=1)) < 0.05 * extent


def test_umap_placement_is_deterministic(ref: Reference) -> None:
    rec = synth.synthetic_recording(TEST_SEED, 3, duration_s=5.0)
    a, b = (scoring.score_recording(rec.table(), ref) for _ in range(2))
    np.testing.assert_array_equal(a.umap, b.umap)


def test_too_few_valid_frames_is_not_scorable(ref: Reference) -> None:
    rec = synth.synthetic_recording(TEST_SEED, 0, duration_s=5.0)
    t = rec.table()
    valid = np.zeros_like(t.valid)
    valid[:10] = True
    res = scoring.score_recording(AngleTable(t.times_s, t.values, valid), ref)
    assert not res.scorable
    assert res.score is None and res.D is None and res.percentile is None
    assert res.frames_used == 10 and "10 of 110" in res.reason and "22" in res.reason
    assert res.umap.shape == (0, 2)
    out = res.as_dict()
    assert json.loads(json.dumps(out)) == out and out["score"] is None


def test_frames_with_nan_angles_are_excluded_even_if_marked_valid(ref: Reference) -> None:
    rec = synth.synthetic_recording(TEST_SEED, 0, duration_s=5.0)
    t = rec.table()
    values = t.values.copy()
    values[::2, 3] = np.nan
    res = scoring.score_recording(AngleTable(t.times_s, values, t.valid), ref)
    assert res.scorable and res.frames_used == int((t.valid & ~np.isnan(values[:, 3])).sum())
    assert np.isnan(values[res.frame_index]).sum() == 0


def test_as_dict_is_json_without_arrays(ref: Reference) -> None:
    out = _score(ref, 1).as_dict()
    assert json.loads(json.dumps(out)) == out
    assert set(out) >= {"score", "D", "B", "percentile", "frames_used", "reference_version"}
    assert out["synthetic_reference"] is True


def test_fuzzy_membership_matches_umaps_own(ref: Reference) -> None:
    from umap.umap_ import compute_membership_strengths, smooth_knn_dist

    t = synth.synthetic_recording(TEST_SEED, 1, duration_s=3.0).table()
    feats = scoring.features(t.values[t.valid], ref)
    dists, idx = ref.umap_index().kneighbors(feats, 20)
    dists[0, 0] = 0.0  # an exact match gets weight 1
    d32 = dists.astype(np.float32)
    sigmas, rhos = smooth_knn_dist(d32, 20.0, local_connectivity=0.0)
    _, _, vals, _ = compute_membership_strengths(
        idx.astype(np.int32), d32, sigmas, rhos, bipartite=True
    )
    ours = embedding.fuzzy_membership(dists, 20)
    np.testing.assert_allclose(ours.ravel(), vals, rtol=2e-3, atol=1e-6)
    assert ours[0, 0] == 1.0


def test_the_reference_stores_its_filter_settings(ref: Reference, tmp_path) -> None:
    from worker.pipeline import reference
    from worker.pipeline.filtering import FilterParams

    assert ref.filtering == FilterParams().as_dict()
    assert ref.filtering_params() == FilterParams()
    assert ref.summary()["filtering"]["method"] == "gated-butterworth"
    reference.save_reference(ref, tmp_path / "r.bbtref")
    assert reference.load_reference(tmp_path / "r.bbtref").filtering == ref.filtering


def _legacy(ref: Reference) -> Reference:
    """``ref`` as a reference written before filter settings were stored (no such key)."""
    from dataclasses import replace

    from worker.pipeline.reference import fileformat

    old = replace(ref, filtering=None)
    meta = fileformat._ref_metadata(old)
    assert "filtering" not in meta
    arrays = {n: getattr(old, n) for n in fileformat.ARRAYS}
    return fileformat.assemble(meta, arrays, fileformat.content_hash(meta, arrays))


def test_other_filter_settings_are_refused_with_a_reason(ref: Reference, tmp_path) -> None:
    from worker.pipeline import reference
    from worker.pipeline.filtering import UNFILTERED, FilterParams

    table = synth.synthetic_recording(TEST_SEED, 0, duration_s=5.0).table()
    other = scoring.score_recording(table, ref, FilterParams(cutoff_hz=4.0))
    assert not other.scorable and other.score is None
    assert "other filter settings" in other.reason and "cutoff_hz" in other.reason
    assert not scoring.score_recording(table, ref, UNFILTERED).scorable
    # An old reference (no settings stored) was built unfiltered: filtered angles are refused.
    path = tmp_path / "old.bbtref"
    reference.save_reference(_legacy(ref), path)
    old = reference.load_reference(path)
    assert old.filtering is None and old.filtering_params() == UNFILTERED
    refused = scoring.score_recording(table, old)
    assert not refused.scorable and "Rebuild the reference" in refused.reason


def test_scoring_a_folder_recomputes_its_angles_with_the_references_settings(
    ref: Reference, tmp_path
) -> None:
    from worker.pipeline.artifacts import read_summary, write_summary
    from worker.pipeline.filtering import UNFILTERED
    from worker.pipeline.kinematics import KinematicsParams, compute_angles

    rec = synth.synthetic_recording(TEST_SEED, 1, duration_s=SECONDS)
    folder = synth.write_recording(rec, tmp_path / "rec", plot=False)
    summary = read_summary(folder)
    summary.pop("schema")
    summary["filtering"] = UNFILTERED.as_dict()  # as if analysed without filtering
    write_summary(folder / "summary.json", summary)
    # angles.csv holds the filtered angles; the folder is re-filtered from keypoints.npz: the
    # same frames, so the same score as scoring the recording directly.
    direct = scoring.score_recording(rec.table(), ref)
    again = scoring.score_folder(folder, ref)
    assert again.scorable and again.score == pytest.approx(direct.score, rel=1e-9)
    # Against an old, unfiltered reference the folder's (filtered) angles are recomputed raw.
    summary["filtering"] = rec.angles.filtering
    write_summary(folder / "summary.json", summary)
    old = _legacy(ref)
    raw = compute_angles(rec.pose, rec.pitch_deg, params=KinematicsParams(filtering=UNFILTERED))
    want = scoring.score_recording(AngleTable(raw.times_s, raw.values, raw.valid), old, UNFILTERED)
    assert scoring.score_folder(folder, old).score == pytest.approx(want.score, rel=1e-9)


def test_members_must_share_their_filter_settings() -> None:
    from worker.pipeline import reference
    from worker.pipeline.errors import ReferenceBuildError
    from worker.pipeline.filtering import UNFILTERED, FilterParams

    new = {"filtering": {**FilterParams().as_dict(), "noise_deg": {}}}
    assert reference.common_filtering([new, new]) == FilterParams()
    assert reference.common_filtering([{}, {"angles": {}}]) == UNFILTERED  # before filtering
    with pytest.raises(ReferenceBuildError, match="2 different filter settings"):
        reference.common_filtering([new, {}])
