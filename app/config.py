"""The one typed settings object; the only place that reads the environment (prefix ``BBT_``).

Embedded default (no servers): a SQLite file, media and a file-based Celery broker, all under
``BBT_VAR_DIR`` (``./var``). Production sets ``BBT_ENVIRONMENT=production``,
``BBT_SECRET_KEY``, ``BBT_DATABASE_URL=postgresql+psycopg://...`` and
``BBT_BROKER_URL=redis://...``; a default secret is refused outside development.
"""

from __future__ import annotations

from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any, Literal

from pydantic import model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_SECRET = "change-me-development-only"  # refused outside development


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="BBT_", env_file=".env", extra="ignore")

    # Pipeline
    max_video_seconds: float = 300.0
    min_video_seconds: float = 3.0
    pose_backend: str = "mediapipe"
    pose_workers: int = 0  # 1 = decode in the models' thread (no decode-ahead; for debugging)
    # GPU pose backend (SAM 3D Body): weights from local paths, never downloaded.
    sam3d_body_checkpoint: Path | None = None
    sam3d_body_mhr_path: Path | None = None
    sam3d_body_detector_path: Path | None = None
    gpu_device: str = "cuda"
    # GPU calibration backends, each run in its own environment (README "GPU backends").
    segman_python: Path | None = None  # that environment's interpreter
    segman_repo: Path | None = None
    segman_config: Path | None = None
    segman_checkpoint: Path | None = None
    sam3d_objects_python: Path | None = None
    sam3d_objects_repo: Path | None = None
    sam3d_objects_config: Path | None = None  # checkpoints/<tag>/pipeline.yaml
    var_dir: Path = Path("var")
    # Faces blurred in every picture the app writes (overlays, calibration frame); off only by
    # an explicit admin choice (BBT_FACE_BLUR=0). Blurring the stored video is per upload.
    face_blur: bool = True

    # Web
    environment: Literal["development", "test", "production"] = "development"
    # empty in development: a random key made once per install in var_dir (app.security)
    secret_key: str = ""
    session_max_age_s: int = 12 * 3600  # a login's absolute lifetime
    session_idle_s: int = 8 * 3600  # a login unused this long ends
    cookie_secure: bool = False  # forced on in production
    trusted_origins: str = ""  # comma-separated extra origins a POST may come from (a proxy's)
    login_window_s: int = 15 * 60  # failed logins counted over this window ...
    login_max_failures_account: int = 5  # ... per e-mail address
    login_max_failures_address: int = 20  # ... per client address
    password_hash_concurrency: int = 2  # argon2 hashes at once per process (64 MiB each)
    max_upload_mb: int = 1024
    password_time_cost: int = 3  # argon2id parameters (argon2-cffi's defaults)
    password_memory_kib: int = 65536
    upload_chunk_kb: int = 1024

    # Storage: empty = derived from var_dir
    database_url: str = ""
    media_dir: Path | None = None
    deleted_retention_days: int = 30  # a deleted recording can be purged (files too) after this
    sql_echo: bool = False
    db_pool_size: int = 5  # connections per process to a server database (+ db_max_overflow)
    db_max_overflow: int = 10
    db_pool_timeout_s: float = 30.0  # a request waiting longer for a connection fails

    # Jobs: empty broker = kombu's "filesystem" transport under var_dir/broker
    broker_url: str = ""
    result_backend: str = ""
    broker_visibility_timeout_s: int = 3600  # an unacknowledged job is redelivered after this
    broker_restore_interval_s: int = 10  # how often workers look for such jobs
    queue_prefix: str = ""  # tests use a prefix so they never share queues with a dev stack
    start_worker: bool = True  # `bbt serve` also starts one worker process
    sweep_interval_s: float = 15.0  # each worker re-sends unsent and lost jobs this often
    worker_lost_after_s: float = 30.0  # a running job whose lease is older lost its worker

    @model_validator(mode="after")
    def _refuse_default_secret(self) -> Settings:
        if self.secret_key == DEFAULT_SECRET:  # public: never a key, even in development
            self.secret_key = ""
        if self.environment != "development" and not self.secret_key:
            raise ValueError(
                "BBT_SECRET_KEY must be set outside development (BBT_ENVIRONMENT="
                f"{self.environment}); generate one with: python -c "
                "'import secrets; print(secrets.token_urlsafe(32))'"
            )
        if self.environment == "production" and len(self.secret_key) < 32:
            raise ValueError("BBT_SECRET_KEY must have at least 32 characters in production.")
        return self

    # ---- derived values ----------------------------------------------------------------------

    @property
    def db_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.var_dir / 'bbt.sqlite3').resolve()}"

    @property
    def secure_cookies(self) -> bool:
        """Secure cookies (and HSTS): when asked for, and always in production."""
        return self.cookie_secure or self.environment == "production"

    @cached_property
    def media_root(self) -> Path:
        # cached: pages resolve media paths dozens of times (a filesystem call each)
        return (self.media_dir or self.var_dir / "media").resolve()

    @property
    def upload_tmp_dir(self) -> Path:
        return self.media_root / "tmp"

    @property
    def broker_dir(self) -> Path:
        return (self.var_dir / "broker").resolve()

    @property
    def celery_broker_url(self) -> str:
        return self.broker_url or "filesystem://"

    @property
    def embedded_broker(self) -> bool:
        return self.celery_broker_url.startswith("filesystem")

    @property
    def celery_result_backend(self) -> str:
        if self.result_backend:
            return self.result_backend
        if self.broker_url.startswith(("redis://", "rediss://")):
            return self.broker_url
        return f"file://{(self.var_dir / 'results').resolve()}"

    @property
    def broker_transport_options(self) -> dict[str, Any]:
        if self.embedded_broker:
            folder = str(self.broker_dir / "queue")
            return {
                "data_folder_in": folder,
                "data_folder_out": folder,
                "control_folder": str(self.broker_dir / "control"),
                "store_processed": False,
            }
        return {
            "visibility_timeout": self.broker_visibility_timeout_s,
            "unacked_restore_interval": self.broker_restore_interval_s,
            "unacked_restore_throttle": 1,
        }

    @property
    def heartbeat_dir(self) -> Path:
        return (self.var_dir / "heartbeats").resolve()

    @property
    def max_upload_bytes(self) -> int:
        return self.max_upload_mb * 1024 * 1024

    def pose_backend_options(self) -> tuple[tuple[str, Any], ...]:
        """Constructor options of the configured pose backend (``pose.base.create_estimator``)."""
        per_backend: dict[str, dict[str, Any]] = {
            "sam3d_body": {
                "checkpoint_path": self.sam3d_body_checkpoint,
                "mhr_path": self.sam3d_body_mhr_path,
                "detector_path": self.sam3d_body_detector_path,
                "device": self.gpu_device,
            },
        }
        return tuple(sorted(per_backend.get(self.pose_backend, {}).items()))

    def analysis_params(self, backend: str | None = None, workers: int | None = None) -> Any:
        """``worker.pipeline.analysis.AnalysisParams`` from these settings (CLI and worker)."""
        from worker.pipeline.analysis import AnalysisParams
        from worker.pipeline.video import VideoParams

        chosen = self if backend is None else self.model_copy(update={"pose_backend": backend})
        return AnalysisParams(
            video=VideoParams(
                min_duration_s=self.min_video_seconds, max_duration_s=self.max_video_seconds
            ),
            backend=chosen.pose_backend,
            backend_options=chosen.pose_backend_options(),
            workers=self.pose_workers if workers is None else workers,
            faces=self.face_blur_params(),
        )

    def face_blur_params(self) -> Any:
        """``worker.pipeline.faces.FaceBlurParams`` from these settings."""
        from worker.pipeline.faces import FaceBlurParams

        return FaceBlurParams(enabled=self.face_blur)

    def queue(self, name: str) -> str:
        return f"{self.queue_prefix}{name}"

    def ensure_dirs(self) -> None:
        """Create the local folders the embedded default writes into."""
        for d in (self.var_dir, self.media_root, self.upload_tmp_dir, self.heartbeat_dir):
            Path(d).mkdir(parents=True, exist_ok=True)
        if self.embedded_broker:
            for sub in ("queue", "control"):
                (self.broker_dir / sub).mkdir(parents=True, exist_ok=True)
            (self.var_dir / "results").mkdir(parents=True, exist_ok=True)


@lru_cache
def get_settings() -> Settings:
    return Settings()
