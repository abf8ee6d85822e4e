"""Settings: the embedded default needs no server; production refuses the default secret."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.config import DEFAULT_SECRET, Settings


@pytest.fixture(autouse=True)
def _clean_env(monkeypatch: pytest.MonkeyPatch) -> None:
    import os

    for key in list(os.environ):
        if key.startswith("BBT_"):
            monkeypatch.delenv(key)


def test_embedded_defaults(tmp_path: Path) -> None:
    s = Settings(_env_file=None, var_dir=tmp_path)  # type: ignore[call-arg]
    assert s.db_url == f"sqlite:///{tmp_path.resolve() / 'bbt.sqlite3'}"
    assert s.media_root == tmp_path.resolve() / "media"
    assert s.celery_broker_url == "filesystem://"
    assert s.embedded_broker
    assert s.celery_result_backend.startswith("file://")
    assert s.broker_transport_options["data_folder_in"].startswith(str(tmp_path.resolve()))
    s.ensure_dirs()
    assert (tmp_path / "broker" / "queue").is_dir()


def test_production_settings() -> None:
    s = Settings(
        _env_file=None,
        environment="production",
        secret_key="x" * 40,  # type: ignore[call-arg]
        database_url="postgresql+psycopg://u@db/bbt",
        broker_url="redis://redis:6379/0",
    )
    assert s.db_url.startswith("postgresql+psycopg://")
    assert not s.embedded_broker
    assert s.celery_result_backend == "redis://redis:6379/0"
    assert "visibility_timeout" in s.broker_transport_options


@pytest.mark.parametrize("env", ["production", "test"])
def test_default_secret_refused_outside_development(env: str) -> None:
    with pytest.raises(ValueError, match="BBT_SECRET_KEY"):
        Settings(_env_file=None, environment=env, secret_key=DEFAULT_SECRET)  # type: ignore[call-arg]


def test_env_prefix(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("BBT_MAX_UPLOAD_MB", "7")
    assert Settings(_env_file=None).max_upload_bytes == 7 * 1024 * 1024  # type: ignore[call-arg]


def test_face_blur_setting_reaches_the_pipeline(monkeypatch: pytest.MonkeyPatch) -> None:
    assert Settings(_env_file=None).analysis_params().faces.enabled  # type: ignore[call-arg]
    monkeypatch.setenv("BBT_FACE_BLUR", "false")
    assert not Settings(_env_file=None).analysis_params().faces.enabled  # type: ignore[call-arg]
