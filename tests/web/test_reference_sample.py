"""A ``.bbtref`` carries its healthy-angle sample (issue 12): a report against an imported
reference draws the built reference's exact healthy boxes; an old file without the sample
falls back to the features, and the page says so. SYNTHETIC DATA throughout."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app import report_figures, storage
from app.models import ReferenceSet
from app.services import healthy_sample
from tests.reference.old_files import without_angle_sample
from tests.web.report_seed import seed_patient
from worker.pipeline import reference

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")  # UMAP's n_jobs note


def _import(client: Any, token: str, body: bytes) -> ReferenceSet:
    headers = {"X-CSRF-Token": token, "Content-Type": "application/octet-stream"}
    r = client.post("/admin/references/import?filename=shared.bbtref&synthetic=1",
                    content=body, headers=headers)  # fmt: skip
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _report(auth: Any, client: Any, db: Any, ref: ReferenceSet, out: Path) -> str:
    """The report page of a one-visit synthetic patient scored against ``ref`` (made active
    directly: the page refuses a synthetic reference for real patients)."""
    ref.status = "active"
    db.commit()
    client.cookies.clear()
    auth.login()
    p = seed_patient(db, out, severities=(0.5,))
    return client.get(f"/patients/{p.id}/report").text


def test_build_export_import_gives_the_built_sample_and_exact_boxes(
    auth: Any, client: Any, db: Any, synthetic_reference: Path, tmp_path: Path
) -> None:
    built = reference.load_reference(synthetic_reference)
    assert built.healthy_angle_sample is not None and len(built.healthy_angle_sample) > 1000
    ref = db.get(
        ReferenceSet, _import(client, auth.login("admin"), synthetic_reference.read_bytes())
    )
    stored = storage.media_path(ref.artifact_path)
    assert stored.read_bytes() == synthetic_reference.read_bytes()  # the file is kept as sent
    side = reference.load_healthy_angles(stored.parent / reference.HEALTHY_ANGLES)
    np.testing.assert_array_equal(side, built.healthy_angle_sample)
    # ... and it is the build's own sample beside the original file
    own = reference.load_healthy_angles(synthetic_reference.parent / reference.HEALTHY_ANGLES)
    np.testing.assert_array_equal(side, own)
    boxes = healthy_sample.healthy_boxes(ref)
    assert boxes is not None and boxes.source == "sample"
    exact = report_figures.percentiles(built.healthy_angle_sample)
    np.testing.assert_array_equal(boxes.quantiles, exact)
    # the rebuild from 9 finger PCs would have drawn other finger boxes (so this can fail)
    rebuilt = report_figures.percentiles(healthy_sample.angles_from_features(built))
    assert np.abs(rebuilt[:, :14] - exact[:, :14]).max() > 0.05
    np.testing.assert_allclose(rebuilt[:, 14:], exact[:, 14:], atol=1e-3)  # arm: stored as is

    html = _report(auth, client, db, ref, tmp_path / "p")
    assert '"name": "healthy"' in html and 'id="healthy-boxes-source"' not in html


def test_the_sample_inside_the_file_is_used_when_none_is_beside_it(
    db: Any, synthetic_reference: Path, tmp_path: Path
) -> None:
    folder = tmp_path / "copied"
    folder.mkdir()
    shutil.copyfile(synthetic_reference, folder / "reference")  # the .bbtref alone
    ref = ReferenceSet(version="R-COPIED", status="ready", synthetic=True,
                       artifact_path=str(folder / "reference"), baseline_b=16.0)  # fmt: skip
    db.add(ref)
    db.commit()
    boxes = healthy_sample.healthy_boxes(ref)
    assert boxes is not None and boxes.source == "file"
    built = reference.load_reference(synthetic_reference)
    np.testing.assert_array_equal(
        boxes.quantiles, report_figures.percentiles(built.healthy_angle_sample)
    )


def test_an_old_file_falls_back_to_the_features_and_the_page_says_so(
    auth: Any, client: Any, db: Any, synthetic_reference: Path, tmp_path: Path
) -> None:
    old_path = tmp_path / "old.bbtref"
    old = without_angle_sample(reference.load_reference(synthetic_reference))
    reference.save_reference(old, old_path)
    ref = db.get(ReferenceSet, _import(client, auth.login("admin"), old_path.read_bytes()))
    assert ref.content_hash == old.content_hash  # the old file's own hash, unchanged
    stored = storage.media_path(ref.artifact_path)
    assert not (stored.parent / reference.HEALTHY_ANGLES).exists()
    boxes = healthy_sample.healthy_boxes(ref)
    assert boxes is not None and boxes.source == "features" and boxes.components == 9
    np.testing.assert_array_equal(
        boxes.quantiles, report_figures.percentiles(healthy_sample.angles_from_features(old))
    )

    html = _report(auth, client, db, ref, tmp_path / "p")
    assert '"name": "healthy"' in html  # the grey boxes are still drawn
    note = html.split('id="healthy-boxes-source"', 1)[1].split("</p>", 1)[0]
    assert "R-SYN-TEST carries no healthy angle sample" in note
    assert "written before reference files carried one" in note
    assert "9 finger principal components" in note and "approximate" in note
