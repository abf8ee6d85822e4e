"""Headless Chromium: log in, create a patient and a visit, upload a clip, watch the progress
bar reach done, see the score and the UMAP plot. Screenshots go to test-artifacts/."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from .browser import log_in
from .conftest import PASSWORD, purge_queues

pytestmark = [pytest.mark.browser, pytest.mark.slow]


def _clip(request: pytest.FixtureRequest) -> tuple[Path, bool]:
    try:
        return request.getfixturevalue("person_clip"), True
    except pytest.skip.Exception:
        return request.getfixturevalue("blank_clip"), False


def test_therapist_flow(
    request: pytest.FixtureRequest, web_env: dict[str, str], auth: Any, live_server: str,
    page: Any, start_worker: Any, artifacts_dir: Path, stand_in_reference: Any,
) -> None:  # fmt: skip
    clip, has_person = _clip(request)
    purge_queues(web_env)
    start_worker("browser")
    auth.make_user("therapist", "browser@clinic.test")
    shot = lambda name: page.screenshot(path=str(artifacts_dir / f"web-{name}.png"), full_page=True)  # noqa: E731

    page.goto(f"{live_server}/patients")
    assert "/login" in page.url
    page.fill("input[name=email]", "browser@clinic.test")
    page.fill("input[name=password]", PASSWORD)
    page.click("button[type=submit]")
    page.wait_for_url("**/patients")
    page.click("text=New patient")
    page.fill("input[name=code]", "BROWSER-01")
    page.fill("input[name=birth_year]", "1962")
    page.select_option("select[name=affected_side]", "right")
    page.click("button:has-text('Save')")
    page.wait_for_url("**/patients/*")
    page.fill("#new-visit input[name=fma_ue]", "38")
    page.click("#new-visit button")
    page.wait_for_url("**/visits/*")
    shot("1-visit")
    page.set_input_files("#upload-file", str(clip))
    page.select_option("#upload-form select[name=hand]", "right")
    page.select_option("#upload-form select[name=side]", "MI")
    page.fill("#upload-form input[name=block_count]", "37")
    page.click("#upload-button")
    page.wait_for_url("**/recordings/*", timeout=60_000)
    shot("2-processing")
    page.wait_for_selector("#status[data-status=done], #status[data-status=failed]",
                           timeout=240_000)  # fmt: skip
    page.wait_for_load_state("load")
    if not has_person:
        assert "No person was found" in page.inner_text("#failure-reason")
        shot("3-failed")
        return
    page.wait_for_selector("#umap-plot[data-rendered='1']", timeout=30_000)
    assert page.inner_text("#score-value").strip()
    assert "R-STAND-IN" in page.inner_text("#score-reference")
    assert page.locator("#umap-plot .main-svg").count() > 0
    shot("3-done")


def test_demo_dashboard_screenshots(
    db: Any, auth: Any, live_server: str, page: Any, artifacts_dir: Path
) -> None:
    """The synthetic clinic's report and reference pages render their Plotly figures (the
    WebGL ones too) under the Content-Security-Policy, with no violation reported."""
    from app.models import Patient, ReferenceSet
    from app.services.demo import load_demo

    violations: list[str] = []
    page.on(
        "console", lambda m: violations.append(m.text) if "Content Security" in m.text else None
    )

    load_demo(db, healthy_subjects=3, duration_s=12.0)
    patient = db.query(Patient).filter_by(code="SYN-P01").one()
    ref = db.query(ReferenceSet).one()
    auth.make_user("admin", "admin@clinic.test")
    log_in(page, live_server, "admin@clinic.test", PASSWORD)
    page.goto(f"{live_server}/patients/{patient.id}/report")
    for plot in ("score-plot", "blocks-plot", "umap-plot", "arm-plot", "finger-plot"):
        page.wait_for_selector(f"#{plot}[data-rendered='1'] .main-svg", timeout=30_000)
    assert "SYNTHETIC" in page.inner_text("h1")
    assert "WebGL is not supported" not in page.inner_text("#umap-plot")  # scattergl drew
    assert page.locator("#umap-plot canvas").count() > 0
    page.screenshot(path=str(artifacts_dir / "web-report.png"), full_page=True)
    page.goto(f"{live_server}/admin/references/{ref.id}")
    page.wait_for_selector("#umap-plot[data-rendered='1'] .main-svg", timeout=30_000)
    page.screenshot(path=str(artifacts_dir / "web-reference.png"), full_page=True)
    page.goto(f"{live_server}/admin/users")
    assert violations == []


def test_therapist_reads_a_three_visit_report(
    db: Any, auth: Any, live_server: str, page: Any, artifacts_dir: Path,
    active_reference: Any, tmp_path: Path,
) -> None:  # fmt: skip
    """The report of three visits says what the score means, where healthy is, what change
    is noise, shows per-visit angles, the norms line and a two-visit comparison, and prints."""
    from worker.pipeline.kinematics import ANGLE_NAMES

    from .report_seed import seed_patient

    out = artifacts_dir / "report-walk"
    out.mkdir(exist_ok=True)
    patient = seed_patient(db, tmp_path, noise={n: 0.5 for n in ANGLE_NAMES} | {"trunk": 40.0})
    auth.make_user("therapist", "walk@clinic.test")
    log_in(page, live_server, "walk@clinic.test", PASSWORD)
    assert page.locator("#patients td.latest-score").first.inner_text().strip()[0].isdigit()
    page.click(f"text={patient.code}")
    page.click("text=Report across visits")
    page.wait_for_selector("#score-plot[data-rendered='1'] .main-svg", timeout=30_000)
    page.screenshot(path=str(out / "1-report.png"), full_page=True)

    assert "times as far from the most similar healthy movement" in page.inner_text(
        "#score-sentence"
    )
    assert "Healthy range:" in page.inner_text("#healthy-band")
    legend = page.locator("#score-plot .legend").text_content() or ""
    assert "healthy range" in legend and "healthy median" in legend  # the band is drawn
    assert page.locator("#score-plot .scatterlayer .trace").count() >= 3  # MI, band, median
    assert "more than noise: ±" in page.inner_text("#noise-threshold")
    assert page.inner_text("#score-series").count("→") == 2
    page.wait_for_selector("#arm-plot[data-rendered='1'] .main-svg", timeout=30_000)
    assert "trunk flexion from vertical" in page.inner_text("#arm-plot")
    headers = page.locator("#angle-table thead th").all_inner_texts()
    assert len(headers) == 4  # the angle, then one column per visit
    assert page.locator("#angle-table tbody tr").count() == 18
    assert "index finger PIP flexion" in page.inner_text("#angle-table")
    assert "Norms not loaded" in page.inner_text("#norms")
    assert "Mathiowetz" in page.inner_text("#norms-citations")
    cmp_text = page.inner_text("#compare-table")
    assert "FMA-UE" in cmp_text and "Score, MI" in cmp_text and "Blocks in 60 s, MI" in cmp_text
    page.click("#compare-angles-MI >> xpath=ancestor::details/summary")
    assert "within noise" in page.inner_text("#compare-angles-MI")  # trunk: under 40°
    page.click("#compare-full")
    page.wait_for_selector("#umap-plot[data-rendered='1'] .main-svg", timeout=30_000)
    assert page.locator("#umap-plot .legend .traces").count() == 3  # healthy + two visits
    page.screenshot(path=str(out / "2-compare.png"), full_page=True)

    page.go_back()
    page.wait_for_selector("#score-plot[data-rendered='1']", timeout=30_000)
    page.emulate_media(media="print")
    assert page.locator("nav.top").is_hidden() and page.locator("#print").is_hidden()
    assert page.locator("#score-meaning").is_visible() and page.locator(".print-only").is_visible()
    page.screenshot(path=str(out / "3-print.png"), full_page=True)
    for fmt in ("A4", "Letter"):
        pdf = out / f"report-{fmt}.pdf"
        page.pdf(path=str(pdf), format=fmt, print_background=True)
        assert pdf.read_bytes()[:5] == b"%PDF-" and pdf.stat().st_size > 20_000
