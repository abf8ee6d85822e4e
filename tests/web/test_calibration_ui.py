"""Calibration on the recording page: overlay, banner, manual corners, saved camera setups.

An "analysed recording" here is a synthetic analysis folder (``synth``: real keypoints.npz, so
``artifacts.recalibrate`` works without pose) plus a rendered BBT scene as its calibration frame,
whose true rim corners and camera pitch are known.
"""

from __future__ import annotations

import csv
import hashlib
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app import storage
from app.angle_labels import LABELS
from app.config import get_settings
from app.figures import UNCALIBRATED_TRUNK
from app.models import AuditEvent, CameraSetup, Recording, Score
from app.services import analyses
from tests.conftest import csrf
from worker import jobs
from worker.pipeline import analyze_file, artifacts
from worker.pipeline.camera import Calibration

SCENE_SEED = 5


@dataclass
class Analysed:
    rec: Recording
    folder: Path
    scene: Any


def _angles(folder: Path) -> dict[str, np.ndarray]:
    with (folder / "angles.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) if r[k] else np.nan for r in rows]) for k in rows[0]}


def _digest(folder: Path) -> dict[str, str]:
    names = ("angles.csv", "summary.json", "keypoints.npz")
    return {n: hashlib.sha256((folder / n).read_bytes()).hexdigest() for n in names}


@pytest.fixture()
def analysed(db: Any, factory: Any) -> Analysed:
    """A done patient recording: synthetic analysis + a rendered box scene as its frame."""
    from worker.pipeline import synth
    from worker.pipeline.calibration.scenes import SceneParams, render_scene

    root = get_settings().media_root / "analyses" / "syn"
    manifest = synth.write_synthetic_set(
        root, 1, "trunk_compensation", 0.6, 11, duration_s=8.0, plot=False
    )
    with manifest.open(newline="") as fh:
        src = manifest.parent / next(csv.DictReader(fh))["folder"]
    rec = factory("recording", side="MI", status="done", progress=1.0, synthetic=True)
    folder = get_settings().media_root / "analyses" / str(rec.id)
    shutil.copytree(src, folder)
    scene = render_scene(SCENE_SEED, SceneParams(occluders=False))
    artifacts.write_calibration_frame(scene.frames[0], folder)
    rec.artifact_dir = str(folder.relative_to(get_settings().media_root))
    db.commit()
    analyses.store(db, recording=rec, folder=folder)
    db.commit()
    db.expire_all()
    rec = db.get(Recording, rec.id)
    # the automatic method was unsure: its estimate was withheld, as the job does
    artifacts.recalibrate(folder, UNTRUSTED)
    analyses.store(db, recording=rec, folder=folder)
    db.commit()
    return Analysed(rec, folder, scene)


UNTRUSTED = Calibration(
    31.0, 6.6, "auto", 0.2,
    {"best_frame": 0, "box_corners_px": [[100, 200], [500, 200], [480, 120], [120, 120]],
     "horizon_px": [[0.0, -40.0], [639.0, -35.0]], "image_size": [640, 360],
     "reason": "Not applied: the estimate from the box is not trusted: the fitted box does not "
               "match what was found well enough (confidence 0.20, 0.60 needed)."},
    trusted=False,
)  # fmt: skip


def _post_corners(client: Any, rid: int, token: str, corners: Any) -> Any:
    text = ",".join(f"{v:.2f}" for v in np.asarray(corners, float).ravel())
    return client.post(
        f"/recordings/{rid}/calibration", data={"csrf_token": token, "corners": text}
    )


def test_untrusted_estimate_draws_no_box_and_offers_three_fixes(
    auth: Any, client: Any, analysed: Analysed
) -> None:
    auth.login()
    html = client.get(f"/recordings/{analysed.rec.id}").text
    assert 'id="calibration-banner"' in html and "uncalibrated" in html
    assert "confidence 0.20, 0.60 needed" in html  # why
    assert 'id="calib-outline"' not in html and 'id="calib-horizon"' not in html
    assert "box rim as estimated" not in html and "No box is drawn: there is no trusted" in html
    assert 'id="calibration-fixes"' in html
    for way in ("Printed marker", "Box corners", "Camera setup"):
        assert way in html
    assert "front-left, front-right, back-right, back-left" in html
    assert "pitch 31.0°, roll 6.6° (not trusted, not applied)" in html
    assert 'id="calibration-trusted">no; not applied' in html
    assert 'id="setup-form"' not in html  # an untrusted estimate is not a setup to reuse
    assert f'src="/recordings/{analysed.rec.id}/calibration/frame.jpg"' in html
    assert 'id="calib-form"' in html and 'name="corners"' in html
    assert "/static/calibrate.js" in html
    r = client.get(f"/recordings/{analysed.rec.id}/calibration/frame.jpg")
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
    assert r.content[:3] == b"\xff\xd8\xff"
    summary = artifacts.read_summary(analysed.folder)["calibration"]
    assert summary["trusted"] is False and summary["applied"] is False
    assert summary["reason"].startswith("Not applied")


def test_old_untrusted_but_applied_row_draws_no_box(
    auth: Any, client: Any, db: Any, analysed: Analysed
) -> None:
    """A row from before trust existed: applied at confidence 0.22, no ``trusted`` key."""
    cal = analysed.rec.calibration
    assert cal is not None
    cal.pitch_deg, cal.roll_deg, cal.confidence = -11.7, 0.0, 0.22
    cal.details = {"box_corners_px": [[1, 2], [3, 4], [5, 6], [7, 8]], "image_size": [640, 360],
                   "horizon_px": [[0.0, 50.0], [639.0, 60.0]]}  # fmt: skip
    db.commit()
    auth.login()
    html = client.get(f"/recordings/{analysed.rec.id}").text
    assert "not trusted (confidence 0.22) but was applied" in html
    assert 'id="calib-outline"' not in html and 'id="calib-horizon"' not in html
    assert 'id="calibration-fixes"' in html


def test_saved_setup_applied_to_an_untrusted_recording(
    auth: Any, client: Any, db: Any, analysed: Analysed, monkeypatch: pytest.MonkeyPatch
) -> None:
    from app.services import jobs as web_jobs

    monkeypatch.setattr(web_jobs, "enqueue_scoring", lambda **k: None)
    row = CameraSetup(name="Room 2", pitch_deg=20.0, roll_deg=1.0, method="corners",
                      confidence=1.0, image_width=1920, image_height=1080)  # fmt: skip
    db.add(row)
    db.commit()
    before = _angles(analysed.folder)["trunk_deg"]
    token = auth.login()
    html = client.get(f"/recordings/{analysed.rec.id}").text
    assert 'id="apply-setup-form"' in html and "Room 2" in html
    assert UNCALIBRATED_TRUNK in html  # the angle plot names the trunk for what it is
    r = client.post(f"/recordings/{analysed.rec.id}/calibration/setup",
                    data={"csrf_token": token, "setup_id": str(row.id)})  # fmt: skip
    assert r.status_code == 303
    db.expire_all()
    cal = db.get(Recording, analysed.rec.id).calibration
    assert cal.method == "setup" and cal.pitch_deg == 20.0 and cal.details["trusted"] is True
    assert cal.details["applied"] is True and "Room 2" in cal.details["reason"]
    assert not np.allclose(_angles(analysed.folder)["trunk_deg"], before, equal_nan=True)
    html = client.get(f"/recordings/{analysed.rec.id}").text
    assert 'id="calibration-banner"' not in html and 'id="calibration-fixes"' not in html
    assert UNCALIBRATED_TRUNK not in html and LABELS["trunk"] in html


def test_uncalibrated_recording_asks_for_manual(
    auth: Any, client: Any, db: Any, analysed: Analysed
) -> None:
    cal = analysed.rec.calibration
    assert cal is not None
    cal.method, cal.pitch_deg, cal.confidence = "uncalibrated", None, 0.0
    db.commit()
    auth.login()
    html = client.get(f"/recordings/{analysed.rec.id}").text
    assert 'id="calibration-banner"' in html and "uncalibrated" in html
    assert 'id="setup-form"' not in html  # nothing to save as a setup


def test_manual_corners_recalibrate_and_rescore(
    auth: Any,
    client: Any,
    db: Any,
    analysed: Analysed,
    active_reference: Any,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from app.services import jobs as web_jobs
    from worker.pipeline import artifacts
    from worker.pipeline.calibration import calibrate_frames

    rid = analysed.rec.id
    assert jobs.run_scoring(rid, active_reference.id) == "scored"
    db.expire_all()
    old_ratio = db.query(Score).one().ratio
    before = _angles(analysed.folder)
    # what recalibrate makes of the library's corners result, on a copy of the folder
    scene = analysed.scene
    clicked = np.round(scene.corners_px[[2, 0, 3, 1]], 2)  # any click order, as posted
    expected_cal = calibrate_frames([(0, scene.frames[0])], "corners", corners=clicked.ravel())
    copy = analysed.folder.with_name("expected")
    shutil.copytree(analysed.folder, copy)
    artifacts.recalibrate(copy, expected_cal)
    expected = _angles(copy)
    queued: list[tuple[int, int]] = []

    def enqueue(*, recording_id: int, reference_set_id: int) -> None:
        queued.append((recording_id, reference_set_id))
        jobs.run_scoring(recording_id, reference_set_id)  # what the worker does

    monkeypatch.setattr(web_jobs, "enqueue_scoring", enqueue)
    token = auth.login()
    r = _post_corners(client, rid, token, clicked)
    assert r.status_code == 303 and r.headers["location"].endswith(f"/recordings/{rid}#calibration")

    db.expire_all()
    rec = db.get(Recording, rid)
    cal = rec.calibration
    assert cal.method == "corners"
    assert cal.pitch_deg == pytest.approx(scene.camera.pitch_deg, abs=0.1)
    assert cal.roll_deg == pytest.approx(scene.camera.roll_deg, abs=0.1)
    assert len(cal.details["box_corners_px"]) == 4 and len(cal.details["horizon_px"]) == 2
    after = _angles(analysed.folder)
    assert not np.allclose(after["trunk_deg"], before["trunk_deg"], equal_nan=True)
    np.testing.assert_allclose(after["trunk_deg"], expected["trunk_deg"], atol=1e-3)
    for name in ("elbow_deg", "index_mcp_deg", "wrist_deg"):
        np.testing.assert_array_equal(after[name], before[name])
    assert rec.angle_series.stats["trunk"]["median"] == pytest.approx(
        float(np.nanmedian(expected["trunk_deg"][expected["valid"] == 1])), abs=0.01
    )
    summary = artifacts.read_summary(analysed.folder)
    assert summary["calibration"]["method"] == "corners"
    assert (analysed.folder / "calibration_frame.jpg").is_file()  # kept by the swap
    assert not list(analysed.folder.parent.glob(f"{rid}.*"))  # no work folders left behind
    # the score was re-queued against the active reference and recomputed
    assert queued == [(rid, active_reference.id)]
    score = db.query(Score).one()
    assert score.reference_version == "R-SYN-TEST" and score.ratio != old_ratio
    events = db.query(AuditEvent).filter_by(action="calibrate", object_id=rid).all()
    assert len(events) == 1 and events[0].detail == "corners"
    html = client.get(f"/recordings/{rid}").text
    assert f"pitch {cal.pitch_deg:.1f}°" in html  # the flash
    assert 'id="calibration-banner"' not in html
    assert f"{cal.pitch_deg:.1f}°</dd>" in html


@pytest.mark.parametrize(
    ("corners", "message"),
    [
        ([[10, 10], [200, 12], [190, 150]], "four top-rim corners of the box (3 points"),
        ([[100, 100]] * 4, "do not outline the box"),
        ([[10, 10], [100, 10], [200, 10], [300, 10]], "do not outline the box"),
        ([[230, 145], [409, 145], [411, 72], [228, 72]], "upright surface"),  # on the wall
        ([[100, 300], [500, 300], [300, 200], [300, 250]], "inside the other three"),
    ],
    ids=["three-points", "same-point", "collinear", "wall", "concave"],
)
def test_bad_corners_change_nothing(
    auth: Any,
    client: Any,
    db: Any,
    analysed: Analysed,
    active_reference: Any,
    monkeypatch: pytest.MonkeyPatch,
    corners: list[list[float]],
    message: str,
) -> None:
    from app.services import jobs as web_jobs

    queued: list[Any] = []
    monkeypatch.setattr(web_jobs, "enqueue_scoring", lambda **k: queued.append(k))
    rid = analysed.rec.id
    files = _digest(analysed.folder)
    token = auth.login()
    r = _post_corners(client, rid, token, corners)
    assert r.status_code == 303
    html = client.get(f"/recordings/{rid}").text
    assert "Manual calibration not applied" in html and message in html
    db.expire_all()
    rec = db.get(Recording, rid)
    assert rec.calibration.method == "auto" and rec.calibration.confidence == 0.2
    assert _digest(analysed.folder) == files
    assert queued == []
    assert db.query(AuditEvent).filter_by(action="calibrate").count() == 0


def test_corners_need_an_analysed_recording(auth: Any, client: Any, factory: Any) -> None:
    rec = factory("recording", status="failed", error_reason="x")
    token = auth.login()
    r = _post_corners(client, rec.id, token, np.arange(8.0) * 40)
    assert r.status_code == 303
    assert "once the recording has been analysed" in client.get(f"/recordings/{rec.id}").text
    assert client.get(f"/recordings/{rec.id}/calibration/frame.jpg").status_code == 404


def test_corners_post_needs_csrf(auth: Any, client: Any, analysed: Analysed) -> None:
    auth.login()
    r = client.post(f"/recordings/{analysed.rec.id}/calibration", data={"corners": "1,2"})
    assert r.status_code == 403


def _clip_16x9(path: Path) -> Path:
    """A 4 s, 640×360 clip of a rendered box scene (nobody in view)."""
    import cv2

    from worker.pipeline.calibration.scenes import SceneParams, render_scene

    frame = render_scene(SCENE_SEED, SceneParams(occluders=False)).frames[0]
    bgr = cv2.cvtColor(frame, cv2.COLOR_RGB2BGR)
    out = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), 22.0, (640, 360))
    for i in range(88):
        img = bgr.copy()
        cv2.circle(img, (40 + 3 * i, 40), 8, (0, 0, 255), -1)  # frames differ a little
        out.write(img)
    out.release()
    return path


def test_saved_setup_used_by_later_upload(
    auth: Any,
    client: Any,
    db: Any,
    factory: Any,
    analysed: Analysed,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from app.services import jobs as web_jobs
    from worker.pipeline import calibration as pipeline_calibration

    monkeypatch.setattr(web_jobs, "enqueue_scoring", lambda **k: None)
    monkeypatch.setattr(web_jobs, "enqueue_analysis", lambda *a, **k: "t")
    token = auth.login()
    scene = analysed.scene
    assert _post_corners(client, analysed.rec.id, token, scene.corners_px).status_code == 303
    # save it as a named setup (a duplicate name is refused)
    r = client.post(
        f"/recordings/{analysed.rec.id}/camera-setup",
        data={"csrf_token": token, "name": "Room 2 tripod"},
    )
    assert r.status_code == 303
    setup = db.query(CameraSetup).one()
    assert setup.method == "corners" and setup.source == f"recording #{analysed.rec.id}"
    assert setup.pitch_deg == pytest.approx(scene.camera.pitch_deg, abs=0.1)
    assert (setup.image_width, setup.image_height) == (640, 360) and setup.focal_px
    assert setup.created_by is not None and setup.created_by.role == "therapist"
    client.post(
        f"/recordings/{analysed.rec.id}/camera-setup",
        data={"csrf_token": token, "name": "Room 2 tripod"},
    )
    assert "already exists" in client.get(f"/recordings/{analysed.rec.id}").text
    assert db.query(CameraSetup).count() == 1
    listing = client.get("/camera-setups")
    assert listing.status_code == 200 and "Room 2 tripod" in listing.text
    # the upload form offers it; an upload with it stores the choice
    visit = factory("visit")
    form = client.get(f"/visits/{visit.id}").text
    assert f'<option value="{setup.id}">Room 2 tripod' in form
    clip = _clip_16x9(tmp_path / "box.mp4")
    r = client.post(
        f"/visits/{visit.id}/recordings?hand=right&side=LI&filename=box.mp4"
        f"&camera_setup={setup.id}",
        content=clip.read_bytes(),
        headers={"X-CSRF-Token": token},
    )
    assert r.status_code == 201, r.text
    rid = int(r.json()["id"])
    assert db.get(Recording, rid).camera_setup_id == setup.id
    # the job calibrates from the setup and never runs the automatic method
    methods: list[str] = []
    real = pipeline_calibration.calibrate_video
    cals: list[Any] = []

    def spy(*args: Any, **kwargs: Any) -> Any:
        methods.append(args[2] if len(args) > 2 else kwargs.get("method", "auto"))
        return real(*args, **kwargs)

    real_calibrate = analyze_file.calibrate

    def spy_calibrate(*args: Any) -> Any:
        cals.append(real_calibrate(*args))
        return cals[-1]

    monkeypatch.setattr(pipeline_calibration, "calibrate_video", spy)
    monkeypatch.setattr(analyze_file, "calibrate", spy_calibrate)
    assert jobs.run_analysis(rid) == "failed"  # nobody in view: fails after calibrating
    assert methods == ["setup"]
    cal = cals[0]
    assert cal.method == "setup" and cal.details["setup"] == "Room 2 tripod"
    assert cal.pitch_deg == pytest.approx(setup.pitch_deg)
    assert len(cal.details["horizon_px"]) == 2  # the overlay can draw it


def test_setup_from_another_frame_shape_falls_back_to_auto(
    db: Any, blank_clip: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from worker.pipeline import calibration as pipeline_calibration
    from worker.pipeline import video

    row = CameraSetup(name="Portrait", pitch_deg=20.0, roll_deg=0.0, method="corners",
                      confidence=1.0, image_width=360, image_height=640)  # fmt: skip
    db.add(row)
    db.commit()
    methods: list[str] = []
    real = pipeline_calibration.calibrate_video

    def spy(*args: Any, **kwargs: Any) -> Any:
        methods.append(args[2])
        return real(*args, **kwargs)

    monkeypatch.setattr(pipeline_calibration, "calibrate_video", spy)
    info = video.probe(blank_clip, video.VideoParams())
    cal = analyze_file.calibrate(blank_clip, info, analyses.saved_setup(row))
    assert methods[:2] == ["setup", "auto"] and cal.method != "setup"


def test_setup_needs_a_name_and_a_calibration(
    auth: Any, client: Any, db: Any, analysed: Analysed
) -> None:
    token = auth.login("admin")
    client.post(f"/recordings/{analysed.rec.id}/camera-setup", data={"csrf_token": token})
    assert "Give the camera setup a name" in client.get(f"/recordings/{analysed.rec.id}").text
    cal = analysed.rec.calibration
    assert cal is not None
    cal.pitch_deg = None
    db.commit()
    client.post(
        f"/recordings/{analysed.rec.id}/camera-setup", data={"csrf_token": token, "name": "X"}
    )
    assert "uncalibrated" in client.get(f"/recordings/{analysed.rec.id}").text
    assert db.query(CameraSetup).count() == 0
    assert client.get("/camera-setups").status_code == 200  # admins list them too


@pytest.mark.slow
@pytest.mark.media
def test_real_clip_with_setup_stores_frame_and_setup_calibration(
    client: Any, db: Any, upload: Any, person_clip: Path
) -> None:
    row = CameraSetup(name="Tripod", pitch_deg=25.0, roll_deg=1.5, method="corners", confidence=1.0,
                      image_width=1280, image_height=720, focal_px=1000.0)  # fmt: skip
    db.add(row)
    db.commit()
    r = upload(person_clip, camera_setup=row.id)
    assert r.status_code == 201, r.text
    rid = int(r.json()["id"])
    assert jobs.run_analysis(rid) == "done"
    db.expire_all()
    rec = db.get(Recording, rid)
    assert rec.calibration.method == "setup" and rec.calibration.pitch_deg == 25.0
    assert rec.calibration.details["setup"] == "Tripod"
    assert (storage.media_path(rec.artifact_dir) / "calibration_frame.jpg").is_file()
    html = client.get(f"/recordings/{rid}").text
    assert 'id="calib-horizon"' in html and "camera setup “Tripod”" in html
    assert client.get(f"/recordings/{rid}/calibration/frame.jpg").status_code == 200
    # the frame is the video's own size, so clicked corners share its pixels
    import cv2

    img = cv2.imread(str(storage.media_path(rec.artifact_dir) / "calibration_frame.jpg"))
    assert img.shape[:2] == (rec.media["height"], rec.media["width"])


def test_anonymous_cannot_fetch_frame(client: Any, analysed: Analysed) -> None:
    r = client.get(f"/recordings/{analysed.rec.id}/calibration/frame.jpg")
    assert r.status_code == 303 and r.headers["location"].startswith("/login")
    token = csrf(client)
    r = client.post(
        f"/recordings/{analysed.rec.id}/calibration",
        data={"csrf_token": token, "corners": "1,2,3,4,5,6,7,8"},
    )
    assert r.status_code == 401


@pytest.mark.browser
@pytest.mark.slow
def test_browser_click_four_corners(
    auth: Any, db: Any, analysed: Analysed, live_server: str, page: Any, artifacts_dir: Path
) -> None:
    """Headless Chromium: click the rim's corners on the frame, apply, see the new pitch."""
    from .browser import log_in
    from .conftest import PASSWORD

    auth.make_user("therapist", "calib@clinic.test")
    rid = analysed.rec.id
    log_in(page, live_server, "calib@clinic.test", PASSWORD)
    page.goto(f"{live_server}/recordings/{rid}")
    assert page.is_visible("#calibration-banner")
    assert page.locator("#calib-outline").count() == 0  # an untrusted estimate: no box drawn
    assert page.inner_text("#calib-next") == "front-left"
    page.wait_for_function("document.getElementById('calib-img').complete")
    box = page.locator("#calib-svg").bounding_box()
    scale = box["width"] / 640.0
    corners = analysed.scene.corners_px
    page.locator("#calib-svg").click(position={"x": 5.0, "y": 5.0})  # a wrong click ...
    page.click("#calib-reset")  # ... undone
    assert page.inner_text("#calib-count") == "0"
    for x, y in corners:
        page.locator("#calib-svg").click(position={"x": float(x) * scale, "y": float(y) * scale})
    assert page.inner_text("#calib-count") == "4"
    assert page.locator("#calib-clicks circle").count() == 4
    page.screenshot(path=str(artifacts_dir / "web-calibration-1-clicked.png"), full_page=True)
    page.click("#calib-submit")
    page.wait_for_selector("#calibration-method:has-text('corners')")
    pitch = float(page.inner_text("#calibration-pitch").rstrip("°"))
    assert pitch == pytest.approx(analysed.scene.camera.pitch_deg, abs=1.5)
    assert not page.is_visible("#calibration-banner")
    assert page.locator("#calib-outline").count() == 1
    page.screenshot(path=str(artifacts_dir / "web-calibration-2-applied.png"), full_page=True)


def test_older_recording_gets_its_frame_from_the_video(
    auth: Any, client: Any, db: Any, analysed: Analysed, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Analysed before frames were kept: the frame is decoded from the video when asked for."""
    from app.services import jobs as web_jobs

    monkeypatch.setattr(web_jobs, "enqueue_scoring", lambda **k: None)
    frame = analysed.folder / "calibration_frame.jpg"
    frame.unlink()
    videos = get_settings().media_root / "videos"
    videos.mkdir(parents=True, exist_ok=True)
    _clip_16x9(videos / "old.mp4")
    analysed.rec.video_path = "videos/old.mp4"
    db.commit()
    token = auth.login()
    assert 'id="calib-form"' in client.get(f"/recordings/{analysed.rec.id}").text
    r = client.get(f"/recordings/{analysed.rec.id}/calibration/frame.jpg")
    assert r.status_code == 200 and frame.is_file()
    assert (
        _post_corners(client, analysed.rec.id, token, analysed.scene.corners_px).status_code == 303
    )
    db.expire_all()
    assert db.get(Recording, analysed.rec.id).calibration.method == "corners"
    (videos / "old.mp4").unlink()
    frame.unlink()
    assert "cannot be calibrated by hand" in client.get(f"/recordings/{analysed.rec.id}").text


def test_admin_deletes_a_setup_recordings_keep_calibration(
    auth: Any, client: Any, db: Any, factory: Any
) -> None:
    setup = CameraSetup(name="Old <tripod>", pitch_deg=20.0, roll_deg=0.0, method="corners",
                        confidence=1.0)  # fmt: skip
    db.add(setup)
    db.commit()
    rec = factory("recording", camera_setup_id=setup.id)
    token = auth.login("admin")
    html = client.get("/camera-setups").text
    assert "Old &lt;tripod&gt;" in html and f'id="delete-setup-{setup.id}"' in html
    r = client.post(f"/camera-setups/{setup.id}/delete", data={"csrf_token": token})
    assert r.status_code == 303
    db.expire_all()
    assert db.query(CameraSetup).count() == 0
    assert db.get(Recording, rec.id).camera_setup_id is None
    assert db.query(AuditEvent).filter_by(action="delete", object_type="camera_setup").count() == 1
    assert client.post("/camera-setups/999/delete", data={"csrf_token": token}).status_code == 404


@pytest.mark.slow
def test_manual_corners_rescored_by_a_real_worker(
    web_env: dict[str, str],
    auth: Any,
    client: Any,
    db: Any,
    analysed: Analysed,
    active_reference: Any,
    start_worker: Any,
) -> None:
    """The re-scoring job goes through Redis to a real Celery worker after the commit."""
    import time

    from .conftest import purge_queues

    purge_queues(web_env)
    start_worker("calib")
    token = auth.login()
    rid = analysed.rec.id
    assert db.query(Score).count() == 0
    assert _post_corners(client, rid, token, analysed.scene.corners_px).status_code == 303
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        db.expire_all()
        if db.query(Score).filter_by(recording_id=rid).count():
            break
        time.sleep(0.5)
    score = db.query(Score).filter_by(recording_id=rid).one()
    assert score.reference_version == "R-SYN-TEST" and score.scorable
    assert 'id="score-value"' in client.get(f"/recordings/{rid}").text
