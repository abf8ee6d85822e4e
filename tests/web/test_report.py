"""The patient report: what the score means, per-visit angles, norms, comparison, exports."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app import exports, norms, score_meaning
from app.angle_labels import LABELS
from app.config import get_settings
from worker.pipeline.kinematics import ANGLE_NAMES

from .report_seed import seed_patient

# ---- pure parts, known answers -----------------------------------------------------------


def test_mdc_from_test_retest_uses_within_subject_spread() -> None:
    # two subjects, two recordings each: within-subject deviations ±0.05 -> SD_w = √(4·0.0025/2)
    scores = np.array([0.95, 1.05, 1.15, 1.25])
    mdc, method = score_meaning.minimal_change(scores, ["a", "a", "b", "b"])
    assert mdc == pytest.approx(1.96 * math.sqrt(2) * math.sqrt(0.01 / 2))
    assert "test–retest" in method


def test_mdc_without_repeats_falls_back_to_the_healthy_spread() -> None:
    scores = np.array([0.9, 1.0, 1.1])
    mdc, method = score_meaning.minimal_change(scores, ["a", "b", "c"])
    assert mdc == pytest.approx(1.96 * math.sqrt(2) * 0.1)
    assert "conservative" in method


def test_series_read_as_change_or_noise() -> None:
    # "1.03 -> 1.24 -> 1.13" with a noise threshold of 0.15: +0.21 is change, -0.11 is noise
    assert score_meaning.change_verdict(1.24 - 1.03, 0.15) == "change"
    assert score_meaning.change_verdict(1.13 - 1.24, 0.15) == "within noise"
    assert score_meaning.change_verdict(0.3, None) == ""


def test_sentence_places_the_score() -> None:
    rng = score_meaning.healthy_range(np.linspace(0.8, 1.2, 21), [str(i) for i in range(21)])
    assert rng is not None and rng.median == pytest.approx(1.0)
    assert "above the healthy range" in score_meaning.sentence(1.6, rng)
    assert "below the healthy median" in score_meaning.sentence(0.85, rng)
    assert "within the healthy range" in score_meaning.sentence(1.1, rng)


def test_norms_say_what_is_missing_and_never_invent_values() -> None:
    line = norms.norms_line(sex=None, birth_year=None, day=None, hand="right", blocks=40)
    assert "birth year and sex is not recorded" in line
    assert all("1985" in c for c in norms.CITATIONS)  # the table itself: test_norms.py


def test_mot_header_and_rows() -> None:
    t = np.array([0.0, 0.04, 0.08])
    v = np.tile(np.arange(18, dtype=float), (3, 1))
    text = exports.mot(t, v, np.array([True, False, True]), name="rec")
    head, body = text.split("endheader\n")
    assert "nRows=2" in head and "nColumns=19" in head and "inDegrees=yes" in head
    lines = body.strip().split("\n")
    assert lines[0].split("\t") == ["time", *ANGLE_NAMES]
    assert lines[2].split("\t")[0] == "0.0800" and float(lines[2].split("\t")[5]) == 4.0
    with pytest.raises(ValueError):
        exports.mot(t, v[:, :5], np.ones(3, bool))


def test_single_visit_charts_get_a_date_axis_and_a_drawn_healthy_line() -> None:
    from app import report_figures

    fig = report_figures.score_series({"MI": [("2026-03-02", 1.3)]}, None)
    assert fig is not None
    axis = fig["layout"]["xaxis"]
    assert axis["type"] == "date" and axis["range"] == ["2026-02-16", "2026-03-16"]
    line = next(t for t in fig["data"] if t["name"] == "healthy ≈ 1")
    assert line["x"] == axis["range"]  # spans the axis: drawn even for one visit
    assert report_figures.score_series({"MI": []}, None) is None  # empty state, no axes
    assert report_figures.block_series({}) is None
    boxes = report_figures.angle_boxes([], np.zeros((5, 18)), ["trunk"], "Arm")
    assert boxes is None  # healthy alone is not a patient chart


def test_percentiles_match_numpy_and_skip_gaps() -> None:
    import warnings

    from app.report_figures import percentiles

    x = np.random.default_rng(0).normal(size=(101, 18))
    x[::7, 2] = np.nan
    x[:, 5] = np.nan  # an angle never tracked
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        expected = np.nanpercentile(x, [5, 25, 50, 75, 95], axis=0)
    assert np.allclose(percentiles(x), expected, equal_nan=True)
    assert np.isnan(percentiles(x)[:, 5]).all()
    assert percentiles(np.array([[1.0], [3.0]]))[2, 0] == 2.0  # the median of 1 and 3


def test_overlay_previews_spread_over_the_recording() -> None:
    from app.services.results import spread

    names = [f"frame_{i:05d}.png" for i in range(12)]
    picked = spread(names, 6)
    assert picked[0] == names[0] and picked[-1] == names[-1] and len(set(picked)) == 6
    assert spread(names[:3], 6) == names[:3]


def test_every_angle_has_words() -> None:
    assert LABELS["trunk"] == "trunk flexion from vertical"
    assert LABELS["index_pip"] == "index finger PIP flexion (middle joint)"
    assert len(set(LABELS.values())) == 18


# ---- the page -----------------------------------------------------------------------------


def _text(html: str, element_id: str) -> str:
    m = re.search(rf'id="{element_id}"[^>]*>(.*?)</(p|ul|table|section|ol)>', html, re.S)
    assert m, f"#{element_id} missing"
    return re.sub(r"<[^>]+>", "", m.group(1))


def test_report_without_reference_is_an_empty_state(auth: Any, client: Any, factory: Any) -> None:
    auth.login()
    p = factory("patient")
    html = client.get(f"/patients/{p.id}/report").text
    assert "Scores against reference —" not in html and "Scores against reference \n" not in html
    assert "No healthy reference is active" in html
    assert 'id="score-plot-empty"' in html and 'id="blocks-plot-empty"' in html
    assert 'class="plot"' not in html  # no chart with invented axes
    assert "The patient's birth year and sex are not recorded" in html


def test_three_visit_report(
    auth: Any, client: Any, db: Any, active_reference: Any, tmp_path: Path
) -> None:
    auth.login()
    noise = {n: 0.5 for n in ANGLE_NAMES} | {"trunk": 50.0}
    p = seed_patient(db, tmp_path, sides=("MI", "LI"), noise=noise)
    html = client.get(f"/patients/{p.id}/report").text
    sentence = _text(html, "score-sentence")
    assert "times as far from the most similar healthy movement" in sentence
    band = _text(html, "healthy-band")
    assert re.search(r"Healthy range: \d\.\d\d–\d\.\d\d", band) and "median" in band
    assert re.search(r"more than noise: ±\d\.\d\d", _text(html, "noise-threshold"))
    series = _text(html, "score-series")
    assert series.count("→") == 4  # two sides, three visits each
    assert "healthy range" in html and '"fill": "toself"' in html  # the band is drawn
    for name in ANGLE_NAMES:  # all 18 angles in words, per visit
        assert LABELS[name] in html
    assert html.count('<span class="swatch vc') == 6  # one column per visit and side
    assert "Norms not loaded" in html and "Mathiowetz" in html
    assert "Compare two visits" in html and 'id="compare-table"' in html
    assert "within noise" in html  # trunk differences are below its 50° noise
    assert 'id="umap-plot"' in html and "unitless" in html
    assert "FMA-UE" in html and ">35<" in html  # the second visit's FMA-UE
    assert "D / B" in html and "leave-subject-out" in html

    # a clinic's loaded table (SYNTHETIC rows, not the articles' values) is compared with
    table = get_settings().var_dir / norms.TABLE_FILE
    table.write_text("source,sex,age_from,age_to,hand,mean,sd\n" + "".join(
        f"adult,female,{a},{a + 4},{h},50,5\n" for a in range(20, 95, 5) for h in ("right", "left")
    ))  # fmt: skip
    try:
        html = client.get(f"/patients/{p.id}/report").text
        lines = re.findall(r'class="norms-line">([^<]*)<', html)
        assert lines and all(
            re.match(r"\d+ blocks vs norm 50.0 ± 5.0 \(female, ", x) for x in lines
        )
    finally:
        table.unlink()
    listing = client.get("/patients").text  # the list carries the latest score and its trend
    row = listing[listing.index(p.code) :]
    latest = re.search(r'class="latest-score">(\d\.\d\d) <small class="muted">MI, ([\d-]+)', row)
    assert latest and latest.group(2) == "2026-03-02"
    assert re.search(r'class="trend"><span class="[a-z-]+">[↑↓] [+−]\d\.\d\d', row)


def test_compare_page_and_exports(
    auth: Any, client: Any, db: Any, active_reference: Any, tmp_path: Path
) -> None:
    auth.login()
    p = seed_patient(db, tmp_path, severities=(0.6, 0.3))
    v1, v2 = sorted(p.visits, key=lambda v: v.date)
    html = client.get(f"/patients/{p.id}/compare?a={v2.id}&b={v1.id}").text
    assert f"Visit {v1.date} against visit {v2.date}" in html  # put in date order
    for plot in ("arm-plot", "finger-plot", "umap-plot"):
        assert f'id="{plot}"' in html
    csv_text = client.get(f"/patients/{p.id}/report.csv").text
    lines = csv_text.strip().split("\n")
    assert lines[0].startswith("visit_date,fma_ue,recording_id") and len(lines) == 3
    assert lines[1].split(",")[0] == v1.date.isoformat()
    rec = v1.recordings[0]
    mot = client.get(f"/recordings/{rec.id}/angles.mot")
    assert mot.status_code == 200 and "inDegrees=yes" in mot.text
    assert "attachment" in mot.headers["content-disposition"]
    page = client.get(f"/recordings/{rec.id}").text
    assert f"/recordings/{rec.id}/angles.mot" in page


def test_an_uncalibrated_trunk_is_not_known(
    auth: Any, client: Any, db: Any, active_reference: Any, tmp_path: Path
) -> None:
    """A recording analysed uncalibrated has no trunk "flexion from vertical": its trunk cell
    and box are left out and the page says why; its other angles and the calibrated visits'
    trunk stay. Its score is marked doubtful on the report and on its recording page."""
    import json

    from app.models import Recording, Visit

    auth.login()
    p = seed_patient(db, tmp_path, severities=(0.0, 0.5))
    recs = db.query(Recording).join(Visit).filter(Visit.patient_id == p.id).order_by(Visit.date)
    rec, calibrated = recs.all()
    path = get_settings().media_root / rec.artifact_dir / "summary.json"
    summary = json.loads(path.read_text())
    summary["calibration"] |= {"pitch_deg": None, "calibrated": False, "applied": False}
    path.write_text(json.dumps(summary))
    rec.calibration.pitch_deg = None
    rec.calibration.details = {"trusted": False, "applied": False, "reason": "Not applied."}
    db.commit()
    html = client.get(f"/patients/{p.id}/report").text
    rows = re.findall(r'<tr><th scope="row">([^<]*)<br>.*?</th>(.*?)</tr>', html, re.S)
    cells = {label: re.findall(r"<td>([^<]*)</td>", tds) for label, tds in rows}
    trunk, elbow = cells[LABELS["trunk"]], cells[LABELS["elbow"]]
    assert trunk[0] == "—" and re.fullmatch(r"-?\d+\.\d", trunk[1])  # visit 2 is calibrated
    assert all(re.fullmatch(r"-?\d+\.\d", c) for c in elbow)
    note = _text(html, "trunk-unknown")
    assert "Trunk angle not known for " in note and "that recording is uncalibrated" in note
    series = _text(html, "score-series")
    assert re.search(r"MI: \d\.\d\d\*", series) and series.count("*") == 1  # the first only
    assert "Doubtful: that recording is uncalibrated" in _text(html, "score-series-uncalibrated")
    page = client.get(f"/recordings/{rec.id}").text
    assert 'id="score-value"' in page and 'id="score-uncalibrated"' in page
    assert 'id="score-uncalibrated"' not in client.get(f"/recordings/{calibrated.id}").text
    listing = client.get("/patients").text  # the latest visit is calibrated: no mark
    assert re.search(r'class="latest-score">\d\.\d\d <small', listing)
    assert 'id="scores-uncalibrated"' not in listing
    calibrated.calibration.pitch_deg = None  # now the latest one is not
    db.commit()
    listing = client.get("/patients").text
    assert re.search(r'class="latest-score">\d\.\d\d<sup class="doubtful"', listing)
    assert 'id="scores-uncalibrated"' in listing
