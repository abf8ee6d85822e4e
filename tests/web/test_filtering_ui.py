"""The recording page's tracking card: each angle with its noise, the backend named once."""

from __future__ import annotations

import json
import re
from typing import Any

from app.config import get_settings
from app.services import analyses


def _done_recording(db: Any, factory: Any, filtering: bool) -> tuple[Any, dict[str, Any]]:
    from worker.pipeline import synth
    from worker.pipeline.artifacts import finite_json

    rec_synth = synth.synthetic_recording(31, 0, duration_s=5.0)
    rec = factory("recording", side="MI", status="done", progress=1.0)
    folder = get_settings().media_root / "analyses" / str(rec.id)
    synth.write_recording(rec_synth, folder, plot=False)
    summary = json.loads((folder / "summary.json").read_text())
    summary["backend"] = {"name": "mediapipe", "version": "mediapipe 0.10.21"}
    if filtering:
        summary["filtering"] = finite_json(rec_synth.angles.filtering)
    else:
        summary.pop("filtering", None)  # an analysis from before filtering existed
    (folder / "summary.json").write_text(json.dumps(summary))
    rec.artifact_dir = str(folder.relative_to(get_settings().media_root))
    db.commit()
    analyses.store(db, recording=rec, folder=folder)
    db.commit()
    return rec, summary


def test_each_angle_shows_its_noise_and_the_backend_once(
    auth: Any, client: Any, db: Any, factory: Any
) -> None:
    rec, summary = _done_recording(db, factory, filtering=True)
    auth.login()
    html = client.get(f"/recordings/{rec.id}").text
    assert '<dd id="pose-backend">mediapipe 0.10.21</dd>' in html
    assert "mediapipe mediapipe" not in html
    card = html.split('id="angle-noise"')[1].split("</details>")[0]
    noise = summary["filtering"]["noise_deg"]
    for name in ("index_pip", "thumb_ip", "elbow", "trunk"):
        cell = re.search(rf'<td data-angle="{name}">([^<]*)</td>', card)
        assert cell and cell.group(1) == f"{noise[name]:.1f}"
    assert "index PIP" in card and "thumb IP" in card
    assert "gated-butterworth" in card
    assert summary["filtering"]["slow_gate"] is True
    assert "moving slowly, it was smoothed more than in a quick movement" in card
    assert "fingers keeping changes up to 2.0 or 1.0 times a second, the arm 3.0 or 1.5" in card


def test_an_old_unfiltered_analysis_says_so(auth: Any, client: Any, db: Any, factory: Any) -> None:
    rec, _ = _done_recording(db, factory, filtering=False)
    auth.login()
    card = client.get(f"/recordings/{rec.id}").text.split('id="angle-noise"')[1]
    assert "analysed before filtering existed" in card
    assert '<td data-angle="index_pip">–</td>' in card
