"""The people chooser in a real browser (issue 10): a composite of two real people is uploaded
and analysed by a real worker; the recording page shows both people with the patient marked;
clicking the other person's outline re-runs the analysis, and the page then shows that person
measured. Headless Chromium, real PostgreSQL/Redis/Celery, real MediaPipe."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from tests.pipeline import people_clips as pc

from .browser import log_in
from .conftest import PASSWORD, purge_queues

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture()
def two_people_clip(media_dir: Path, tmp_path: Path) -> Path:
    src = pc.read_frames(media_dir / "upper_body_thumbs_up_720p.mp4", 15.0, 3.4, 1.0)
    frames = pc.composite(src, src[7:] + src[:7], (960, 540),
                          pc.Placement(0.55, (128, 120), False, 1280),
                          pc.Placement(0.5, (-60, 150), False, 1280),
                          other_in_front=False)  # fmt: skip
    return pc.write(tmp_path / "two_people.mp4", frames, 15.0)


def test_choosing_the_other_person_reruns_for_her(
    web_env: dict[str, str], db: Any, auth: Any, upload: Any, start_worker: Any,
    live_server: str, page: Any, two_people_clip: Path, artifacts_dir: Path,
) -> None:  # fmt: skip
    from app.models import Recording
    from app.storage import media_path

    purge_queues(web_env)
    start_worker("people")
    resp = upload(two_people_clip, send=True)
    assert resp.status_code in (201, 303), resp.text
    rec_id = int(re.search(r"/recordings/(\d+)", resp.headers.get("location", resp.text))[1])  # type: ignore[index]
    auth.make_user("therapist", "people@clinic.test")
    log_in(page, live_server, "people@clinic.test", PASSWORD)
    page.goto(f"{live_server}/recordings/{rec_id}")
    page.wait_for_selector("#status[data-status=done]", timeout=240_000)
    page.wait_for_selector("#people .person-box", timeout=30_000)
    assert page.locator("#people .person-box").count() == 2
    assert page.locator("#people .person-box.patient").count() == 1
    text = page.inner_text("#people-choice")
    assert "2 people found" in text and "most frontal, central and largest" in text
    # the cue that decided and how often the patient led, from people.json, in words
    assert re.search(r"mostly for being [a-z ]+, ahead on \d+ % of the sampled frames", text)
    first = int(page.locator("#people .person-box.patient").get_attribute("data-person") or -1)
    other = 1 - first
    page.screenshot(path=str(artifacts_dir / "web-people-1.png"), full_page=True)

    # Clicking the other person's outline (people.js presses her button: a CSRF-checked POST).
    page.locator(f"#people .person-box[data-person='{other}']").click(force=True)
    page.wait_for_url(f"**/recordings/{rec_id}")
    page.wait_for_selector("#status[data-status=done]", timeout=240_000)
    page.wait_for_selector("#people .person-box.patient", timeout=30_000)
    marked = page.locator("#people .person-box.patient").get_attribute("data-person")
    assert marked == str(other)
    assert "chosen by the therapist" in page.inner_text("#people-choice")
    page.screenshot(path=str(artifacts_dir / "web-people-2.png"), full_page=True)

    db.expire_all()
    rec = db.get(Recording, rec_id)
    assert rec.person_choice == other
    folder = media_path(rec.artifact_dir)
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["people"]["patient"] == other and summary["people"]["rule"] == "chosen_by_user"


def test_the_people_check_points_at_the_card_on_the_page() -> None:
    from app.services import results
    from worker.pipeline.pose import follow

    assert results.PEOPLE_CHECK == follow.PEOPLE_CHECK  # the same words, kept apart
    line = f"One person in view, taken as the patient. {follow.PEOPLE_CHECK}"
    assert results._page_words(line, healthy=False).endswith(
        "Check the choice under “People in view” below."
    )
    assert "subject's" in results._page_words("The patient's left hand was lost.", healthy=True)
