"""The healthy-angle sample inside a reference file (issue 12): built, saved, hashed, loaded;
an old file without it keeps its hash. SYNTHETIC DATA throughout."""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest

from tests.reference.conftest import members
from tests.reference.old_files import without_angle_sample, without_member
from worker.pipeline import reference
from worker.pipeline.errors import InvalidReferenceError
from worker.pipeline.reference import ReferenceParams, fileformat

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")  # UMAP's n_jobs note


def test_angle_sample_is_evenly_strided_and_bounded() -> None:
    values = np.arange(10, dtype=float)[:, None] * np.ones((1, 18))
    got = fileformat.angle_sample(values, max_frames=4)
    assert got.dtype == np.float32 and got.shape == (4, 18)
    assert got[:, 0].tolist() == [0.0, 3.0, 6.0, 9.0]  # first and last frame kept
    np.testing.assert_array_equal(fileformat.angle_sample(values, max_frames=10), values)
    np.testing.assert_array_equal(fileformat.angle_sample(values, max_frames=0), values)
    assert len(fileformat.angle_sample(np.zeros((50_000, 18)))) == fileformat.SAMPLE_MAX_FRAMES


def test_build_stores_the_valid_frames_raw_angles_and_the_sidecar_matches(tmp_path) -> None:
    m = members(8, 3, seconds=4.0)
    ref = reference.build_reference(m, ReferenceParams(umap_neighbors=8))
    valid = np.concatenate([t.values[t.valid] for _, t in m]).astype(np.float32)
    assert len(valid) < fileformat.SAMPLE_MAX_FRAMES  # so the sample is every valid frame
    np.testing.assert_array_equal(ref.healthy_angle_sample, valid)
    with pytest.raises(ValueError):
        ref.healthy_angle_sample[0, 0] = 1.0  # read-only like every array
    # The sample beside the file (``save_healthy_angles``) is the same frames.
    side = tmp_path / reference.HEALTHY_ANGLES
    reference.save_healthy_angles(side, [t for _, t in m])
    np.testing.assert_array_equal(reference.load_healthy_angles(side), ref.healthy_angle_sample)


def test_sample_round_trips_and_the_hash_covers_it(ref, tmp_path) -> None:
    path = tmp_path / "new.bbtref"
    reference.save_reference(ref, path)
    back = reference.load_reference(path)
    assert back.content_hash == ref.content_hash
    assert back.healthy_angle_sample.shape == (ref.n_frames, 18)  # 12 x 20 s < 20,000 frames
    np.testing.assert_array_equal(back.healthy_angle_sample, ref.healthy_angle_sample)
    # Dropping the sample from the file is an edit the hash catches.
    cut = without_member(path, "healthy_angle_sample.npy", tmp_path / "cut.bbtref")
    with pytest.raises(InvalidReferenceError, match="content hash"):
        reference.load_reference(cut)


def test_an_old_file_without_the_sample_loads_with_its_own_hash(ref, tmp_path) -> None:
    old = without_angle_sample(ref)
    assert old.content_hash != ref.content_hash and old.healthy_angle_sample is None
    path = tmp_path / "old.bbtref"
    reference.save_reference(old, path)
    with zipfile.ZipFile(path) as zf:  # no sample in the file; its hash is the old writer's
        assert "healthy_angle_sample.npy" not in zf.namelist()
        meta = json.loads(zf.read("meta.json"))
        names = [n[: -len(".npy")] for n in zf.namelist() if n.endswith(".npy")]
        arrays = {n: np.load(io.BytesIO(zf.read(f"{n}.npy"))) for n in names}
    assert set(names) == set(fileformat.ARRAYS) | {"healthy_phase", "healthy_phase_distance"}
    assert meta.pop("content_hash") == fileformat.content_hash(meta, arrays) == old.content_hash
    back = reference.load_reference(path)
    assert back.content_hash == old.content_hash and back.healthy_angle_sample is None
    np.testing.assert_array_equal(back.healthy_features, ref.healthy_features)


def test_a_sample_of_the_wrong_shape_is_refused(ref, tmp_path) -> None:
    meta = fileformat._ref_metadata(ref)
    arrays = {**fileformat.stored_arrays(ref), "healthy_angle_sample": np.zeros((5, 3))}
    with pytest.raises(ValueError, match=r"\(n, 18\)"):  # load_reference: InvalidReferenceError
        fileformat.assemble(meta, arrays, fileformat.content_hash(meta, arrays))
