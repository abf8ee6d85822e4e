"""Jobs as the pages and the queue see them (PostgreSQL + Redis): a failed analysis offers a
retry, orphans are requeued, a stale job offers a retry. What a job stores is tested on SQLite
in ``tests/services/test_jobs.py``."""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any

from app.models import Recording
from tests.conftest import csrf
from worker import jobs


def test_failed_analysis_page_shows_reason_and_retry(
    client: Any, db: Any, upload: Any, blank_clip: Path
) -> None:
    r = upload(blank_clip)
    assert r.status_code == 201, r.text
    rid = int(r.json()["id"])
    assert jobs.run_analysis(rid) == "failed"
    page = client.get(f"/recordings/{rid}").text
    assert "No person was found" in page and 'id="retry"' in page
    assert client.get(f"/api/recordings/{rid}/status").json()["error_code"] == "no_person"
    r = client.post(f"/recordings/{rid}/retry", data={"csrf_token": csrf(client, "/patients")})
    assert r.status_code == 303
    db.expire_all()
    assert db.get(Recording, rid).status == "queued" and db.get(Recording, rid).error_reason is None
    assert client.get("/healthz").json()["db"]["ok"]


def test_stale_job_offers_retry(db: Any, factory: Any, auth: Any, client: Any) -> None:
    """Orphans are re-sent by the worker's sweeper (tests/web/test_outages.py); a job stuck
    for an hour offers Retry, a fresh one does not."""
    from app.models import utcnow

    fresh = factory("recording", status="pose", progress=0.4, video_path="videos/x.mp4")
    fresh.heartbeat_at = utcnow()
    old = factory("recording", status="pose", progress=0.4)
    old.updated_at = utcnow() - dt.timedelta(hours=1)
    db.commit()
    auth.login()
    assert 'id="retry"' in client.get(f"/recordings/{old.id}").text
    assert 'id="retry"' not in client.get(f"/recordings/{fresh.id}").text
