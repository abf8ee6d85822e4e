"""The recording page's movement card: video block count beside the therapist's, the flag
when they differ by more than 2, the phase timeline linking to overlays, the per-cycle table."""

from __future__ import annotations

import csv
import json
import shutil
from typing import Any

from app.config import get_settings
from app.services import analyses


def _done_recording(
    db: Any, factory: Any, block_count: int | None, duration_s: float = 60.0
) -> Any:
    from worker.pipeline import synth

    root = get_settings().media_root / "analyses" / f"syn-mv-{duration_s:.0f}"
    manifest = synth.write_synthetic_set(
        root, 1, "healthy", 0.0, 13, duration_s=duration_s, plot=False
    )
    with manifest.open(newline="") as fh:
        src = manifest.parent / next(csv.DictReader(fh))["folder"]
    rec = factory("recording", side="MI", status="done", progress=1.0)
    rec.block_count = block_count
    folder = get_settings().media_root / "analyses" / str(rec.id)
    shutil.copytree(src, folder)
    # two overlays, so each cycle links to the one nearest in time
    (folder / "overlays").mkdir()
    for name in ("frame_00022.png", "frame_00176.png"):
        (folder / "overlays" / name).write_bytes(b"\x89PNG\r\n")
    summary = json.loads((folder / "summary.json").read_text())
    summary["overlays"] = ["overlays/frame_00022.png", "overlays/frame_00176.png"]
    (folder / "summary.json").write_text(json.dumps(summary))
    rec.artifact_dir = str(folder.relative_to(get_settings().media_root))
    db.commit()
    analyses.store(db, recording=rec, folder=folder)
    db.commit()
    return rec, json.loads((folder / "movement.json").read_text())


def test_movement_card_counts_links_and_flags(
    auth: Any, client: Any, db: Any, factory: Any
) -> None:
    rec, movement = _done_recording(db, factory, block_count=3)
    n = movement["transports"]
    assert n >= 40  # 60 s of healthy cycles
    auth.login()
    html = client.get(f"/recordings/{rec.id}").text
    assert f'<dd id="mv-transports">{n}</dd>' in html
    assert '<dd id="mv-therapist">3</dd>' in html
    assert 'id="mv-count-differs"' in html and f"{n - 3} more" in html
    assert html.count('class="mv-seg mv-grasp"') == len(movement["cycles"])
    assert f'href="/recordings/{rec.id}/overlays/frame_00022.png"' in html
    assert f'href="/recordings/{rec.id}/overlays/frame_00176.png"' in html
    assert "<script>" not in html.split('id="movement"')[1].split("</section>")[0]
    assert html.count("<tr><td>") >= len(movement["cycles"])
    assert movement["partition"] == "midline" and 'id="mv-count-midline"' in html  # no box


def test_a_count_checked_against_the_box_has_no_midline_note(
    auth: Any, client: Any, db: Any, factory: Any
) -> None:
    rec, movement = _done_recording(db, factory, block_count=None)
    path = get_settings().media_root / rec.artifact_dir / "movement.json"
    path.write_text(json.dumps(movement | {"partition": "box"}))
    auth.login()
    html = client.get(f"/recordings/{rec.id}").text
    assert 'id="mv-transports"' in html and 'id="mv-count-midline"' not in html


def test_close_counts_are_not_flagged(auth: Any, client: Any, db: Any, factory: Any) -> None:
    rec, movement = _done_recording(db, factory, block_count=None)
    rec.block_count = movement["transports"] - 2
    db.commit()
    auth.login()
    html = client.get(f"/recordings/{rec.id}").text
    assert 'id="movement"' in html and 'id="mv-count-differs"' not in html


def test_a_recording_shorter_than_the_test_is_not_compared(
    auth: Any, client: Any, db: Any, factory: Any
) -> None:
    rec, _ = _done_recording(db, factory, block_count=50, duration_s=10.0)
    auth.login()
    html = client.get(f"/recordings/{rec.id}").text
    assert 'id="mv-count-differs"' not in html  # 10 s of a 60 s test: not comparable
    assert "covers 10.0 s of the 60 s test" in html


def test_a_rerun_keeps_the_previous_result_shown(
    auth: Any, client: Any, db: Any, factory: Any
) -> None:
    rec, movement = _done_recording(db, factory, block_count=None, duration_s=10.0)
    rec.status = "pose"  # e.g. another person chosen: the analysis runs again
    db.commit()
    auth.login()
    html = client.get(f"/recordings/{rec.id}").text
    assert 'id="previous-result"' in html
    assert f'<dd id="mv-transports">{movement["transports"]}</dd>' in html
    assert 'id="valid-fraction"' in html
