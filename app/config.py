"""The one typed settings object; the only place that reads the environment (prefix ``BBT_``)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="BBT_", env_file=".env", extra="ignore")

    # Pipeline
    max_video_seconds: float = 300.0
    min_video_seconds: float = 3.0
    pose_backend: str = "mediapipe"
    pose_workers: int = 0  # 0 = one per CPU core
    var_dir: Path = Path("var")


@lru_cache
def get_settings() -> Settings:
    return Settings()
