"""axe-core on the therapist's pages (patients, patient, visit, report, comparison, recording):
no serious or critical violation. axe-core comes from npm (scripts/install.sh --test puts it in
.venv/npm); the test skips without it."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from .browser import ARGS, CHROMIUM, log_in
from .conftest import PASSWORD
from .report_seed import seed_patient

pytestmark = [pytest.mark.browser]
AXE = Path(sys.prefix) / "npm" / "node_modules" / "axe-core" / "axe.min.js"  # install.sh --test


@pytest.fixture()
def axe_page() -> Iterator[Any]:
    if not Path(CHROMIUM).exists():
        pytest.skip("Chromium is not installed at /usr/bin/chromium")
    if not AXE.exists():
        pytest.skip("axe-core is not installed (scripts/install.sh --test)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        # the app's CSP forbids injected scripts, so axe's context bypasses it (this test only)
        ctx = browser.new_context(bypass_csp=True, viewport={"width": 1280, "height": 900})
        yield ctx.new_page()
        browser.close()


def serious(page: Any) -> list[str]:
    """axe's serious and critical violations on the current page, one line each."""
    page.add_script_tag(path=str(AXE))
    result = page.evaluate("() => axe.run(document, {resultTypes: ['violations']})")
    return [
        f"{v['id']} ({v['impact']}): {v['help']} — "
        + "; ".join(n["target"][0] if n["target"] else "?" for n in v["nodes"][:3])
        for v in result["violations"]
        if v["impact"] in ("serious", "critical")
    ]


def test_pages_have_no_serious_violations(
    db: Any, auth: Any, live_server: str, axe_page: Any, active_reference: Any,
    tmp_path: Path, artifacts_dir: Path,
) -> None:  # fmt: skip
    patient = seed_patient(db, tmp_path, severities=(0.6, 0.4), sides=("MI", "LI"))
    visit = patient.visits[0]
    rec = visit.recordings[0]
    auth.make_user("therapist", "a11y@clinic.test")
    page = axe_page
    log_in(page, live_server, "a11y@clinic.test", PASSWORD)
    found: dict[str, list[str]] = {}
    for name, path in (
        ("patients", "/patients"),
        ("patient", f"/patients/{patient.id}"),
        ("visit", f"/visits/{visit.id}"),
        ("report", f"/patients/{patient.id}/report"),
        ("compare", f"/patients/{patient.id}/compare"),
        ("recording", f"/recordings/{rec.id}"),
    ):
        page.goto(f"{live_server}{path}")
        page.wait_for_load_state("load")
        if page.locator(".plot[data-figure]").count():
            page.wait_for_selector(".plot[data-rendered='1']", timeout=30_000)
        found[name] = serious(page)
        page.screenshot(path=str(artifacts_dir / f"a11y-{name}.png"), full_page=True)
        if name == "visit":  # the upload form follows the patient's affected side (right)
            hand, side = "#upload-form select[name=hand]", "#upload-form select[name=side]"
            assert page.input_value(hand) == "right" and page.input_value(side) == "MI"
            page.select_option(hand, "left")
            assert page.input_value(side) == "LI"
    assert found == {k: [] for k in found}, found
