"""Headless Chromium, real Celery worker on Redis, PostgreSQL: the admin builds a reference with
one doubtful healthy recording left out (its reason shown), activates it, and watches the
patient recordings being re-scored against it. Screenshots go to test-artifacts/ (ignored by
git)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.models import Recording
from worker.pipeline import artifacts

from .browser import log_in
from .conftest import PASSWORD, purge_queues

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def nonsense_calibration(db: Any, rec: Recording) -> None:
    """The issue's bad healthy recording: the marker found at confidence 0.05 and the trunk
    "tilted" to about 160° (an old summary without ``trusted``)."""
    from app import storage
    from worker.pipeline.kinematics import ANGLE_NAMES

    rec.calibration.confidence = 0.05
    rec.calibration.details = {"calibrated": True}
    folder = storage.media_path(rec.artifact_dir)
    table = artifacts.read_angles(folder)
    values = np.array(table.values, copy=True)
    values[:, ANGLE_NAMES.index("trunk")] = 160.0
    bent = artifacts.AngleTable(table.times_s, values, table.valid)
    artifacts.write_angles_csv(folder / artifacts.ANGLES_CSV, bent)  # type: ignore[arg-type]
    db.commit()


def test_admin_builds_activates_and_sees_rescoring(
    web_env: dict[str, str], db: Any, auth: Any, live_server: str, page: Any,
    start_worker: Any, artifacts_dir: Path, active_reference: Any, tmp_path: Path,
    synthetic_reference: Path,
) -> None:  # fmt: skip
    from app.services.demo import add_synthetic_healthy, add_synthetic_patient

    purge_queues(web_env)
    start_worker("refwalk")

    def shot(name: str) -> None:
        page.screenshot(path=str(artifacts_dir / f"web-ref-{name}.png"), full_page=True)

    patient = add_synthetic_patient(db, code="SYN-W", condition="trunk_compensation",
                                    severities=[0.7], out_dir=tmp_path / "p", seed=8,
                                    duration_s=12.0)  # fmt: skip
    ids = add_synthetic_healthy(db, out_dir=tmp_path / "h", subjects=4, seed=31, duration_s=22.0)
    db.commit()
    bad = db.get(Recording, ids[-1])
    nonsense_calibration(db, bad)
    rec_id = patient.visits[0].recordings[0].id
    auth.make_user("admin", "admin@clinic.test")

    log_in(page, live_server, "admin@clinic.test", PASSWORD)
    page.goto(f"{live_server}/admin/references")
    # the bad recording is left out by default, with its reason; the others are in
    assert not page.is_checked(f"#use-{bad.id}")
    assert all(page.is_checked(f"#use-{i}") for i in ids[:-1])
    reasons = page.inner_text(f"#candidate-{bad.id} .reasons")
    assert "calibration not trusted" in reasons and "0.05" in reasons
    assert "Only 3 healthy subjects" in page.inner_text("#subject-advice")
    # Build needs two subjects ticked: the page says so and disables it
    page.uncheck(f"#use-{ids[0]}")
    page.uncheck(f"#use-{ids[1]}")
    assert page.is_disabled("#build-button")
    assert "needs at least 2" in page.inner_text("#build-count")
    page.check(f"#use-{ids[0]}")
    page.check(f"#use-{ids[1]}")
    assert page.is_enabled("#build-button")
    shot("1-candidates")
    # the import form sends the file and shows why it is refused (its version name is taken)
    page.set_input_files("#import-file", str(synthetic_reference))
    page.check("#import-synthetic")
    page.click("#import-button")
    page.wait_for_function("document.getElementById('import-error').textContent.length > 0")
    assert "already called R-SYN-TEST" in page.inner_text("#import-error")

    page.click("#build-button")
    page.wait_for_url("**/admin/references/*")
    page.wait_for_function(
        "document.getElementById('ref-status') && "
        "['ready', 'failed'].includes(document.getElementById('ref-status').textContent)",
        timeout=180_000,
    )
    assert page.inner_text("#ref-status") == "ready", page.inner_text("main")
    version = page.inner_text("h1").split()[1]
    members = page.inner_text("#members")
    assert bad.healthy_subject.code not in members
    assert all(db.get(Recording, i).healthy_subject.code in members for i in ids[:-1])
    assert "Only 3 healthy subjects" in page.inner_text("#subject-advice")
    assert "leaving any one subject out moves B" in page.inner_text("#stability")
    shot("2-built")

    dialogs: list[str] = []
    page.once("dialog", lambda d: (dialogs.append(d.message), d.accept()))
    page.click("#activate")
    page.wait_for_selector("#rescore-progress")
    assert dialogs == [f"Make {version} the active reference? It replaces R-SYN-TEST. Every "
                       "analysed patient recording is re-scored against it."]  # fmt: skip
    assert f"being re-scored against {version}" in page.inner_text(".flash")
    page.goto(f"{live_server}/recordings/{rec_id}")
    card = page.inner_text("#score")
    # while it waits its card says so; once scored it names the new version
    assert f"Being re-scored against {version}" in card or version in card, card
    shot("3-recording-meanwhile")
    page.goto(f"{live_server}/admin/references")
    page.click(f"text={version}")
    page.wait_for_function(
        "(document.getElementById('rescore-count') || {textContent: ''})"
        ".textContent.includes('all done')",
        timeout=180_000,
    )
    assert "2 of 2 analysed patient recordings" in page.inner_text("#rescore-count")
    shot("4-rescored")
    page.goto(f"{live_server}/recordings/{rec_id}")
    assert page.inner_text("#score-reference") == version
    assert "Being re-scored" not in page.inner_text("#score")
    shot("5-recording-rescored")
    purge_queues(web_env)
