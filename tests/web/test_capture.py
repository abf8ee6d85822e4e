"""Phone capture: the page, its gravity samples, and the whole path in headless Chromium.

The browser test records from Chromium's fake camera (a real clip of a person, as a y4m file)
with the gravity sensor overridden through CDP (``Emulation.setSensorOverrideEnabled`` /
``setSensorOverrideReadings``), uploads, lets a real worker analyse it, and reads the pitch and
roll the recording page shows: they must be the chosen gravity's, within 0.5°.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.config import get_settings
from app.models import Recording
from worker.pipeline.calibration.device import gravity_calibration, sidecar_path

from .browser import ARGS, CHROMIUM, log_in
from .conftest import PASSWORD, purge_queues, wait_status

G = 9.80665


def gravity_for(pitch: float, roll: float, angle: int) -> tuple[float, float, float]:
    """The accelerationIncludingGravity a still phone reads (its own axes) when its rear camera
    is pitched/rolled so, with the screen turned by ``angle`` (0 portrait, 90 landscape)."""
    p, r = math.radians(pitch), math.radians(roll)
    up = np.array([-math.sin(r) * math.cos(p), -math.cos(r) * math.cos(p), -math.sin(p)])
    xs, ys, z = up[0], -up[1], -up[2]  # screen axes (x right, y up) and out of the screen
    th = math.radians(angle)
    ax = xs * math.cos(th) + ys * math.sin(th)  # undo the screen's turn
    ay = -xs * math.sin(th) + ys * math.cos(th)
    return ax * G, ay * G, z * G


@pytest.mark.parametrize(("pitch", "roll", "angle"), [(20.0, 3.0, 0), (35.0, -4.0, 90)])
def test_gravity_gives_pitch_and_roll(pitch: float, roll: float, angle: int) -> None:
    rng = np.random.default_rng(1)
    g = np.array(gravity_for(pitch, roll, angle))
    rows = [[t * 33.0, *(g + rng.normal(0, 0.02, 3)), angle] for t in range(90)]
    cal = gravity_calibration(rows)
    assert cal.method == "device" and cal.trusted
    assert cal.pitch_deg == pytest.approx(pitch, abs=0.2)
    assert cal.roll_deg == pytest.approx(roll, abs=0.2)
    assert "held still throughout" in cal.details["reason"]


def test_phone_moved_uses_the_steady_part_and_says_so() -> None:
    steady = gravity_for(25.0, 0.0, 0)
    tilted = gravity_for(45.0, 8.0, 0)
    rows = [[t * 33.0, *(steady if t < 80 else tilted), 0] for t in range(100)]
    cal = gravity_calibration(rows)
    assert cal.trusted and cal.pitch_deg == pytest.approx(25.0, abs=0.1)
    assert cal.details["phone_moved"] and "moved during the recording" in cal.details["reason"]
    # mostly moving: not trusted
    rows = [[t * 33.0, *gravity_for(10.0 + t, 0.0, 0), 0] for t in range(60)]
    cal = gravity_calibration(rows)
    assert not cal.trusted and "held still for only" in cal.details["reason"]


def test_capture_page_and_gravity_upload(auth: Any, client: Any, db: Any, factory: Any) -> None:
    visit = factory("visit")
    token = auth.login()
    r = client.get(f"/visits/{visit.id}/capture")
    assert r.status_code == 200 and "/static/capture.js" in r.text
    assert "camera=(self)" in r.headers["permissions-policy"]
    assert "camera=()" in client.get(f"/visits/{visit.id}").headers["permissions-policy"]
    url = f"/visits/{visit.id}/capture/gravity"
    bad = client.post(url, content=b"[1, 2]", headers={"X-CSRF-Token": token})
    assert bad.status_code == 400
    doc = {"source": "gravitysensor", "samples": [[0, 0.0, 9.8, 0.0, 0]] * 10}
    ok = client.post(url, content=json.dumps(doc).encode(), headers={"X-CSRF-Token": token})
    assert ok.status_code == 201 and ok.json()["token"]
    assert client.post(url, content=b"{}").status_code == 403  # CSRF
    # a malformed token is refused before the video is stored: no recording is made
    up = client.post(f"/visits/{visit.id}/capture/recordings?gravity=bad%20token&hand=left",
                     content=b"not a video", headers={"X-CSRF-Token": token})  # fmt: skip
    assert up.status_code == 400 and "token is not valid" in up.json()["error"]
    assert db.query(Recording).filter(Recording.visit_id == visit.id).count() == 0


def test_pending_samples_whose_video_never_came_are_swept() -> None:
    """Samples left by a closed tab expire; fresh ones (a video still uploading) stay."""
    import os
    import time

    from app.services import capture

    settings = get_settings()
    doc = json.dumps({"source": "devicemotion", "samples": [[0, 0.0, 9.8, 0.0, 0]]}).encode()
    old, fresh = (capture.store_pending(doc, settings=settings) for _ in range(2))
    folder = settings.media_root / "capture"
    stale = time.time() - capture.PENDING_TTL_S - 60
    os.utime(folder / f"{old}.json", (stale, stale))
    capture.store_pending(doc, settings=settings)  # storing sweeps
    assert not (folder / f"{old}.json").exists() and (folder / f"{fresh}.json").exists()


def test_https_certificate_made_once_with_its_fingerprint(tmp_path: Path) -> None:
    import ssl

    from app.commands.serve import ensure_certificate, fingerprint

    if shutil.which("openssl") is None:
        pytest.skip("needs openssl (or the cryptography package)")
    cert, key = ensure_certificate(tmp_path, "192.168.1.20")
    assert key.stat().st_mode & 0o077 == 0
    ssl.create_default_context(ssl.Purpose.CLIENT_AUTH).load_cert_chain(cert, key)
    out = subprocess.run(["openssl", "x509", "-in", str(cert), "-noout", "-fingerprint",
                          "-sha256", "-ext", "subjectAltName"], capture_output=True, text=True,
                         check=True).stdout  # fmt: skip
    assert fingerprint(cert) in out and "192.168.1.20" in out
    again = ensure_certificate(tmp_path)
    assert again == (cert, key) and fingerprint(again[0]) == fingerprint(cert)  # kept


@pytest.fixture()
def camera_page(artifacts_dir: Path, tmp_path: Path, person_clip: Path) -> Iterator[Any]:
    """Headless Chromium whose fake camera plays 4 s of a real clip of a person."""
    if not Path(CHROMIUM).exists() or shutil.which("ffmpeg") is None:
        pytest.skip("needs Chromium at /usr/bin/chromium and ffmpeg")
    from playwright.sync_api import sync_playwright

    y4m = tmp_path / "camera.y4m"
    subprocess.run(["ffmpeg", "-loglevel", "error", "-y", "-i", str(person_clip), "-t", "4",
                    "-vf", "scale=640:360,fps=15", "-pix_fmt", "yuv420p", str(y4m)],
                   check=True)  # fmt: skip
    args = [*ARGS, "--use-fake-device-for-media-stream", "--use-fake-ui-for-media-stream",
            f"--use-file-for-fake-video-capture={y4m}"]  # fmt: skip
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=args)
        ctx = browser.new_context(viewport={"width": 900, "height": 1000})
        yield ctx.new_page()
        browser.close()


def _record(
    page: Any, cdp: Any, base: str, visit_id: int, g: tuple[float, float, float], angle: int
) -> None:
    orientation = {"type": "portraitPrimary" if angle == 0 else "landscapePrimary", "angle": angle}
    cdp.send("Emulation.setDeviceMetricsOverride", {"width": 900, "height": 1000,
             "deviceScaleFactor": 1, "mobile": True, "screenOrientation": orientation})  # fmt: skip
    reading = {"type": "gravity", "reading": {"xyz": {"x": g[0], "y": g[1], "z": g[2]}}}
    cdp.send("Emulation.setSensorOverrideReadings", reading)
    page.goto(f"{base}/visits/{visit_id}/capture")
    page.click("#capture-start")
    page.wait_for_selector("#capture-record:not([disabled])", timeout=20_000)
    page.click("#capture-record")
    try:
        page.wait_for_selector("#capture-stop:not([disabled])", timeout=10_000)
    except Exception as e:
        error = page.inner_text("#capture-error")
        raise AssertionError(f"recording did not start: {error!r}") from e
    for k in range(30):  # the phone's sensor keeps reporting (tiny noise, as real ones do)
        jitter = {"x": g[0] + 0.001 * (k % 3), "y": g[1], "z": g[2]}
        cdp.send(
            "Emulation.setSensorOverrideReadings", {"type": "gravity", "reading": {"xyz": jitter}}
        )
        page.wait_for_timeout(100)
    page.click("#capture-stop")
    page.wait_for_url("**/recordings/*", timeout=60_000)


@pytest.mark.browser
@pytest.mark.slow
@pytest.mark.media
def test_phone_capture_end_to_end(
    web_env: dict[str, str], auth: Any, db: Any, factory: Any, live_server: str,
    camera_page: Any, start_worker: Any, artifacts_dir: Path,
) -> None:  # fmt: skip
    purge_queues(web_env)
    start_worker("capture")
    auth.make_user("therapist", "phone@clinic.test")
    visit = factory("visit")
    page = camera_page
    log_in(page, live_server, "phone@clinic.test", PASSWORD)
    cdp = page.context.new_cdp_session(page)
    cdp.send("Emulation.setSensorOverrideEnabled", {"enabled": True, "type": "gravity"})
    for pitch, roll, angle in ((20.0, 3.0, 0), (35.0, -4.0, 90)):
        _record(page, cdp, live_server, visit.id, gravity_for(pitch, roll, angle), angle)
        rid = int(page.url.rstrip("/").split("/")[-1].split("#")[0])
        rec = wait_status(db, rid, ("done", "failed"), 240)
        video = sidecar_path(get_settings().media_root / rec.video_path)
        assert video.is_file(), "the gravity samples were stored beside the video"
        assert rec.status == "done", rec.error_reason
        # the page reloads itself when the job is done; then it shows the calibration
        page.wait_for_selector("#status[data-status=done]", timeout=60_000)
        page.wait_for_load_state("load")
        page.screenshot(path=str(artifacts_dir / f"web-capture-{angle}.png"), full_page=True)
        assert page.inner_text("#calibration-method").startswith("device")
        assert float(page.inner_text("#calibration-pitch").rstrip("°")) == pytest.approx(
            pitch, abs=0.5
        )
        assert float(page.inner_text("#calibration-roll").rstrip("°")) == pytest.approx(
            roll, abs=0.5
        )
        db.expire_all()
        cal = db.get(Recording, rid).calibration
        assert cal.details["trusted"] is True and cal.details["applied"] is True
        assert cal.details["gravity_source"] == "gravitysensor"
