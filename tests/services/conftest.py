"""Service and job fixtures on the embedded default: a SQLite file and a media folder of this
package's own, no broker. For behaviour that is not the queue (what a job stores, how a build
or a score lands in the rows); the queue itself is tested in ``tests/web`` on Redis."""

from __future__ import annotations

import hashlib
import secrets
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import fresh_session, reset_settings


@pytest.fixture(scope="package")
def sqlite_env(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """The var folder of this package's run (its SQLite file and media folder)."""
    var = tmp_path_factory.mktemp("var-sqlite")
    mp = pytest.MonkeyPatch()
    for key, value in {
        "BBT_ENVIRONMENT": "test",
        "BBT_SECRET_KEY": "test-secret-not-for-production",
        "BBT_VAR_DIR": str(var),
        "BBT_DATABASE_URL": "",
        "BBT_BROKER_URL": "",
        "BBT_POSE_WORKERS": "1",
        "BBT_PASSWORD_TIME_COST": "1",
        "BBT_PASSWORD_MEMORY_KIB": "1024",
    }.items():
        mp.setenv(key, value)
    reset_settings()
    from app import migrate
    from app.config import get_settings

    assert get_settings().db_url.startswith("sqlite:///")
    migrate.upgrade(get_settings().db_url)
    yield var
    mp.undo()
    reset_settings()


@pytest.fixture()
def db(sqlite_env: Path) -> Iterator[Any]:
    """A session on emptied tables and an empty media folder."""
    from sqlalchemy import delete

    from app.db import get_engine
    from app.models import Base

    with get_engine().begin() as conn:
        for table in reversed(Base.metadata.sorted_tables):
            conn.execute(delete(table))
    yield from fresh_session()


@pytest.fixture()
def stored_recording(db: Any, factory: Any, tmp_path: Path) -> Callable[..., Any]:
    """``stored_recording(clip, hand="right")``: a patient recording of ``clip``, stored as an
    upload is (the video moved into the media folder, the row committed), not yet analysed."""
    from app.config import get_settings
    from app.services import recordings, users
    from tests.conftest import PASSWORD

    def make(clip: Path, *, hand: str = "right", camera_setup: str = "") -> Any:
        part = tmp_path / f"{clip.name}.part"
        shutil.copyfile(clip, part)
        data = part.read_bytes()
        stored = recordings.StoredFile(part, hashlib.sha256(data).hexdigest(), len(data))
        meta = recordings.parse_meta(
            hand=hand, side="MI", block_count="", filename=clip.name, camera_setup=camera_setup
        )
        user = users.create_user(
            db, email=f"t{secrets.token_hex(3)}@clinic.test", password=PASSWORD
        )
        rec = recordings.create_recording(
            db, settings=get_settings(), stored=stored, meta=meta, user=user,
            visit=factory("visit"),
        )  # fmt: skip
        db.commit()
        return rec

    return make
