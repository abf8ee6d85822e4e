"""Jobs as the pages and the queue see them (PostgreSQL + Redis): a failed analysis offers a
retry, orphans are requeued, a stale job offers a retry. What a job stores is tested on SQLite
in ``tests/services/test_jobs.py``."""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any

from app.models import Recording
from tests.conftest import csrf
from tests.web.conftest import purge_queues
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


def test_orphans_requeued_and_stale_offers_retry(
    web_env: dict[str, str], db: Any, factory: Any, auth: Any, client: Any
) -> None:
    import redis

    from app.models import utcnow

    purge_queues(web_env)
    rec = factory("recording", status="pose", progress=0.4, video_path="videos/x.mp4")
    assert jobs.requeue_orphans() == [rec.id]
    db.expire_all()
    assert db.get(Recording, rec.id).status == "queued"
    queued = redis.Redis.from_url(web_env["BBT_BROKER_URL"]).llen(
        f"{web_env['BBT_QUEUE_PREFIX']}default"
    )
    assert queued == 1  # the analysis was sent again
    purge_queues(web_env)
    old = factory("recording", status="pose", progress=0.4)
    old.updated_at = utcnow() - dt.timedelta(hours=1)
    db.commit()
    auth.login()
    assert 'id="retry"' in client.get(f"/recordings/{old.id}").text
    assert 'id="retry"' not in client.get(f"/recordings/{rec.id}").text
