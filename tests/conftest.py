"""Fixtures shared by every test package."""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
# CI lays ../shared beside the clone; a user's fresh clone has none, and those tests skip.
MEDIA = Path(os.environ.get("BBT_TEST_MEDIA", ROOT.parent / "shared" / "media"))
MESSI = Path("/usr/share/doc/opencv-doc/examples/data/messi5.jpg")
ARTIFACTS = ROOT / "test-artifacts"
PASSWORD = "correct horse battery"
CSRF_RE = re.compile(r'name="csrf-token" content="([^"]+)"')

os.environ.setdefault("GLOG_minloglevel", "2")  # MediaPipe's C++ log chatter
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / "var" / "numba-cache"))


def pytest_configure(config: pytest.Config) -> None:
    # starlette's TestClient warns that it wants httpx2; not our code.
    config.addinivalue_line("filterwarnings", "ignore::DeprecationWarning:starlette.*")
    config.addinivalue_line("filterwarnings", "ignore:.*httpx2.*")


@pytest.fixture(scope="session")
def media_dir() -> Path:
    if not MEDIA.is_dir():
        pytest.skip(f"real media folder not found at {MEDIA}")
    return MEDIA


@pytest.fixture(scope="session")
def messi_rgb():  # type: ignore[no-untyped-def]
    import cv2

    if not MESSI.is_file():
        pytest.skip("opencv-doc's messi5.jpg is not installed (scripts/install.sh --test)")
    return cv2.cvtColor(cv2.imread(str(MESSI)), cv2.COLOR_BGR2RGB)


@pytest.fixture(scope="session")
def artifacts_dir() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


# ---- the app, users and rows (each test package gives its own ``db`` fixture) ---------


def reset_settings() -> None:
    """Forget the cached settings and engines (after changing the environment)."""
    from app.config import get_settings
    from app.db import reset_caches

    get_settings.cache_clear()
    reset_caches()


def fresh_session() -> Iterator[Any]:
    """An empty media folder and a new session; each package's ``db`` fixture yields from it
    after emptying its own database's tables."""
    import shutil

    from app.config import get_settings
    from app.db import get_sessionmaker

    settings = get_settings()
    shutil.rmtree(settings.media_root, ignore_errors=True)
    settings.ensure_dirs()
    session = get_sessionmaker()()
    yield session
    session.close()


@pytest.fixture()
def app(db: Any) -> Any:
    from app.main import create_app

    return create_app()


@pytest.fixture()
def client(app: Any) -> Iterator[Any]:
    from starlette.testclient import TestClient

    with TestClient(app, follow_redirects=False) as c:
        yield c


def csrf(client: Any, path: str = "/login") -> str:
    m = CSRF_RE.search(client.get(path).text)
    assert m, "no csrf token on the page"
    return m.group(1)


@dataclass
class Auth:
    client: Any
    db: Any

    def make_user(self, role: str, email: str | None = None) -> Any:
        from app.services.users import create_user

        user = create_user(
            self.db, email=email or f"{role}@clinic.test", password=PASSWORD, role=role
        )
        self.db.commit()
        return user

    def login(self, role: str = "therapist") -> str:
        """Log in as a new user of ``role``; returns the session's CSRF token."""
        user = self.make_user(role)
        token = csrf(self.client)
        r = self.client.post(
            "/login", data={"email": user.email, "password": PASSWORD, "csrf_token": token}
        )
        assert r.status_code == 303, r.text
        return csrf(self.client, "/patients")


@pytest.fixture()
def auth(client: Any, db: Any) -> Auth:
    return Auth(client, db)


@pytest.fixture()
def factory(db: Any) -> Callable[..., Any]:
    """``factory("patient"|"visit"|"recording", **fields)`` adds and commits one row."""
    import datetime as dt

    from app.models import HealthySubject, Patient, Recording, Visit

    counter = {"n": 0}

    def make(kind: str, **kw: Any) -> Any:
        counter["n"] += 1
        n = counter["n"]
        if kind == "patient":
            row: Any = Patient(code=kw.pop("code", f"P{n:04d}"), **kw)
        elif kind == "visit":
            patient = kw.pop("patient", None) or make("patient")
            row = Visit(
                patient_id=patient.id, date=kw.pop("date", dt.date(2026, 1, n % 28 + 1)), **kw
            )
        elif kind == "healthy":
            row = HealthySubject(code=kw.pop("code", f"H{n:03d}"), **kw)
        elif kind == "recording":
            visit = kw.pop("visit", None)
            if visit is None and "healthy_subject_id" not in kw:
                visit = make("visit")
            row = Recording(
                visit_id=visit.id if visit else None, hand=kw.pop("hand", "right"), **kw
            )
        else:
            raise ValueError(kind)
        db.add(row)
        db.commit()
        return row

    return make


@pytest.fixture(scope="session")
def blank_clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 4 s, 320×240 clip of moving shapes and nobody in view (made here, no media needed)."""
    import cv2
    import numpy as np

    path = tmp_path_factory.mktemp("clips") / "nobody.mp4"
    out = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), 22.0, (320, 240))
    for i in range(88):
        img = np.full((240, 320, 3), 200, np.uint8)
        cv2.rectangle(img, (20 + i, 60), (80 + i, 120), (40, 90, 200), -1)
        out.write(img)
    out.release()
    return path


@pytest.fixture(scope="session")
def person_clip(media_dir: Path) -> Path:
    return media_dir / "upper_body_thumbs_up_720p.mp4"


# ---- a synthetic healthy reference, built once per session ----------------------------


@pytest.fixture(scope="session")
def synthetic_reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A saved reference built from 4 synthetic healthy subjects (+ healthy_angles.npz)."""
    import csv

    from worker.pipeline import artifacts, reference, synth

    out = tmp_path_factory.mktemp("reference")
    manifest = synth.write_synthetic_set(
        out / "healthy", 4, "healthy", 0.0, 5, duration_s=20.0, plot=False
    )
    with manifest.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    pairs = [
        (
            reference.MemberRecording(r["subject_id"], r["folder"], synthetic=True),
            artifacts.read_angles(manifest.parent / r["folder"]),
        )
        for r in rows
    ]
    ref = reference.build_reference(pairs, reference.ReferenceParams(), None, "R-SYN-TEST")
    reference.save_reference(ref, out / "reference")
    reference.save_healthy_angles(out / reference.HEALTHY_ANGLES, [t for _, t in pairs])
    return out / "reference"


def _active_row(db: Any, path: Path, *, version: str, synthetic: bool) -> Any:
    from app.models import ReferenceSet

    ref = ReferenceSet(
        version=version,
        status="active",
        synthetic=synthetic,
        artifact_path=str(path),
        baseline_b=16.0,
        explained_variance={"ratio": [0.5, 0.2, 0.1]},
    )
    db.add(ref)
    db.commit()
    return ref


@pytest.fixture()
def active_reference(db: Any, synthetic_reference: Path) -> Any:
    """An active ReferenceSet row pointing at the session's synthetic reference."""
    return _active_row(db, synthetic_reference, version="R-SYN-TEST", synthetic=True)


@pytest.fixture()
def stand_in_reference(db: Any, synthetic_reference: Path) -> Any:
    """The same file as a clinic's (non-synthetic) active reference, for tests of the path a
    real recording takes: real recordings are never scored against a synthetic reference."""
    return _active_row(db, synthetic_reference, version="R-STAND-IN", synthetic=False)


@pytest.fixture()
def upload(client: Any, auth: Any, factory: Any) -> Any:
    """``upload(clip, send=False, visit=None, **query)`` posts a clip to a (new) visit as a
    logged-in therapist; returns the response. With ``send=False`` the analysis job is not
    sent (the test runs it itself); ``send=True`` queues it for a real worker."""
    from app.services import jobs

    token = auth.login()

    def post(clip: Path, *, send: bool = False, visit: Any = None, **query: Any) -> Any:
        visit = visit or factory("visit")
        params = {"hand": "right", "side": "MI", "filename": clip.name, **query}
        q = "&".join(f"{k}={v}" for k, v in params.items())
        with pytest.MonkeyPatch.context() as mp:
            if not send:
                mp.setattr(jobs, "enqueue_analysis", lambda *a, **k: "not-sent")
            return client.post(
                f"/visits/{visit.id}/recordings?{q}",
                content=clip.read_bytes(),
                headers={"X-CSRF-Token": token},
            )

    return post
