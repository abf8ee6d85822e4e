"""SQLAlchemy 2 typed models (DESIGN §4). Pydantic/form schemas live in the routes, not here.

Patients are pseudonymous: a code, birth year, sex, sides, diagnosis — never a name.
"""

from __future__ import annotations

import datetime as dt
import enum
from typing import Any

from sqlalchemy import (
    CheckConstraint,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
    event,
    text,
)
from sqlalchemy.orm import (
    Mapped,
    ORMExecuteState,
    Session,
    mapped_column,
    relationship,
    with_loader_criteria,
)

from app.models_accounts import AuditEvent as AuditEvent
from app.models_accounts import LoginFailure as LoginFailure
from app.models_accounts import UserSession as UserSession
from app.models_base import NAMING as NAMING
from app.models_base import Base as Base
from app.models_base import utcnow as utcnow


class Role(enum.StrEnum):
    therapist = "therapist"
    admin = "admin"


class Status(enum.StrEnum):
    """Processing status of a recording, in pipeline order."""

    queued = "queued"
    calibrating = "calibrating"
    pose = "pose"
    scoring = "scoring"
    done = "done"
    failed = "failed"


class RefStatus(enum.StrEnum):
    building = "building"
    ready = "ready"
    active = "active"
    retired = "retired"
    failed = "failed"


SIDES = ("MI", "LI", "dominant", "non-dominant")
HANDS = ("left", "right")


class User(Base):
    __tablename__ = "users"
    id: Mapped[int] = mapped_column(primary_key=True)
    email: Mapped[str] = mapped_column(String(254), unique=True)
    password_hash: Mapped[str] = mapped_column(String(255))
    role: Mapped[str] = mapped_column(String(16), default=Role.therapist.value)
    is_active: Mapped[bool] = mapped_column(default=True)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    last_login_at: Mapped[dt.datetime | None]
    # a one-time password (first admin, made by an admin, reset): changed before anything else
    must_change_password: Mapped[bool] = mapped_column(default=False)
    password_changed_at: Mapped[dt.datetime | None]

    @property
    def is_admin(self) -> bool:
        return self.role == Role.admin.value


class Patient(Base):
    __tablename__ = "patients"
    id: Mapped[int] = mapped_column(primary_key=True)
    code: Mapped[str] = mapped_column(String(64), unique=True)
    birth_year: Mapped[int | None]
    sex: Mapped[str | None] = mapped_column(String(16))
    dominant_hand: Mapped[str | None] = mapped_column(String(8))
    affected_side: Mapped[str | None] = mapped_column(String(8))
    diagnosis: Mapped[str | None] = mapped_column(String(200))
    notes: Mapped[str | None] = mapped_column(Text)
    synthetic: Mapped[bool] = mapped_column(default=False)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    visits: Mapped[list[Visit]] = relationship(
        back_populates="patient", order_by="Visit.date", cascade="all, delete-orphan"
    )
    __table_args__ = ({"sqlite_autoincrement": True},)  # ids name things: never reused


class Visit(Base):
    __tablename__ = "visits"
    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"))
    date: Mapped[dt.date]
    fma_ue: Mapped[int | None]
    notes: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    patient: Mapped[Patient] = relationship(back_populates="visits")
    recordings: Mapped[list[Recording]] = relationship(
        back_populates="visit", order_by="Recording.id", cascade="all, delete-orphan"
    )
    __table_args__ = (
        Index("ix_visits_patient_date", "patient_id", "date"),
        {"sqlite_autoincrement": True},  # ids name things: never reused
    )


class HealthySubject(Base):
    __tablename__ = "healthy_subjects"
    id: Mapped[int] = mapped_column(primary_key=True)
    code: Mapped[str] = mapped_column(String(64), unique=True)
    age: Mapped[int | None]
    sex: Mapped[str | None] = mapped_column(String(16))
    dominant_hand: Mapped[str | None] = mapped_column(String(8))
    notes: Mapped[str | None] = mapped_column(Text)
    synthetic: Mapped[bool] = mapped_column(default=False)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    recordings: Mapped[list[Recording]] = relationship(
        back_populates="healthy_subject", order_by="Recording.id"
    )


class Recording(Base):
    """One video of one hand: either in a patient's visit or in the healthy set.

    Ids are never reused (SQLite AUTOINCREMENT): an id names one upload, its video and its
    ``analyses/<id>/`` folder for good. Deletion is soft: ``deleted_at`` hides the row from every
    ORM query (see ``_hide_deleted_recordings``) until an admin purges it after the retention
    period. At most one live recording holds a given video (``uq_recordings_live_video``).
    """

    __tablename__ = "recordings"
    id: Mapped[int] = mapped_column(primary_key=True)
    # indexed: every patient, visit and report page selects recordings by visit
    visit_id: Mapped[int | None] = mapped_column(
        ForeignKey("visits.id", ondelete="CASCADE"), index=True
    )
    healthy_subject_id: Mapped[int | None] = mapped_column(
        ForeignKey("healthy_subjects.id", ondelete="CASCADE"), index=True
    )
    hand: Mapped[str] = mapped_column(String(8))
    side: Mapped[str | None] = mapped_column(String(16))
    block_count: Mapped[int | None]
    video_sha256: Mapped[str | None] = mapped_column(String(64), index=True)
    video_path: Mapped[str | None] = mapped_column(String(500))
    size_bytes: Mapped[int | None]
    media: Mapped[dict[str, Any] | None]
    status: Mapped[str] = mapped_column(String(16), default=Status.queued.value, index=True)
    stage: Mapped[str | None] = mapped_column(String(32))
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    error_code: Mapped[str | None] = mapped_column(String(64))
    error_reason: Mapped[str | None] = mapped_column(Text)
    artifact_dir: Mapped[str | None] = mapped_column(String(500))
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    task_id: Mapped[str | None] = mapped_column(String(64))
    heartbeat_at: Mapped[dt.datetime | None]  # the running task's lease, renewed by its worker
    synthetic: Mapped[bool] = mapped_column(default=False)
    uploaded_by_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))
    camera_setup_id: Mapped[int | None] = mapped_column(
        ForeignKey("camera_setups.id", ondelete="SET NULL")
    )
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow, onupdate=utcnow)
    started_at: Mapped[dt.datetime | None]
    finished_at: Mapped[dt.datetime | None]
    analysed_sha256: Mapped[str | None] = mapped_column(String(64))  # the video "done" is for
    person_choice: Mapped[int | None]  # the patient, as people.json's index; None = automatic
    deleted_at: Mapped[dt.datetime | None]
    deleted_by_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))

    visit: Mapped[Visit | None] = relationship(back_populates="recordings")
    healthy_subject: Mapped[HealthySubject | None] = relationship(back_populates="recordings")
    camera_setup: Mapped[CameraSetup | None] = relationship()
    calibration: Mapped[RecordingCalibration | None] = relationship(
        back_populates="recording", cascade="all, delete-orphan", uselist=False
    )
    angle_series: Mapped[AngleSeries | None] = relationship(
        back_populates="recording", cascade="all, delete-orphan", uselist=False
    )
    scores: Mapped[list[Score]] = relationship(
        back_populates="recording", cascade="all, delete-orphan", order_by="Score.id"
    )
    __table_args__ = (
        CheckConstraint(
            "(visit_id IS NULL) <> (healthy_subject_id IS NULL)", name="visit_xor_healthy"
        ),
        Index(
            "uq_recordings_live_video",
            "video_sha256",
            unique=True,
            sqlite_where=text("deleted_at IS NULL"),
            postgresql_where=text("deleted_at IS NULL"),
        ),
        {"sqlite_autoincrement": True},
    )

    @property
    def finished(self) -> bool:
        return self.status in (Status.done.value, Status.failed.value)


INCLUDE_DELETED = "include_deleted"  # execution option: also load soft-deleted recordings


@event.listens_for(Session, "do_orm_execute")
def _hide_deleted_recordings(state: ORMExecuteState) -> None:
    """Soft-deleted recordings are left out of every ORM select (lookups by id, relationship
    lists, reports, scoring, jobs) unless it has ``execution_options(include_deleted=True)``;
    refreshing an already-loaded row's columns still works."""
    if (
        state.is_select
        and not state.is_column_load
        and not state.execution_options.get(INCLUDE_DELETED, False)
    ):
        state.statement = state.statement.options(
            with_loader_criteria(
                Recording, lambda cls: cls.deleted_at.is_(None), include_aliases=True
            )
        )


class RecordingCalibration(Base):
    __tablename__ = "calibrations"
    id: Mapped[int] = mapped_column(primary_key=True)
    recording_id: Mapped[int] = mapped_column(
        ForeignKey("recordings.id", ondelete="CASCADE"), unique=True
    )
    method: Mapped[str] = mapped_column(String(32))
    pitch_deg: Mapped[float | None]
    roll_deg: Mapped[float | None]
    confidence: Mapped[float | None]
    details: Mapped[dict[str, Any] | None]
    recording: Mapped[Recording] = relationship(back_populates="calibration")


class CameraSetup(Base):
    """A named camera placement: one calibration reused for later recordings (method "setup")."""

    __tablename__ = "camera_setups"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    pitch_deg: Mapped[float]
    roll_deg: Mapped[float]
    method: Mapped[str] = mapped_column(String(32))  # how it was measured
    confidence: Mapped[float]
    image_width: Mapped[int | None]
    image_height: Mapped[int | None]
    focal_px: Mapped[float | None]
    source: Mapped[str | None] = mapped_column(String(200))  # e.g. "recording #12"
    created_by_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    created_by: Mapped[User | None] = relationship()


class AngleSeries(Base):
    __tablename__ = "angle_series"
    id: Mapped[int] = mapped_column(primary_key=True)
    recording_id: Mapped[int] = mapped_column(
        ForeignKey("recordings.id", ondelete="CASCADE"), unique=True
    )
    artifact_dir: Mapped[str] = mapped_column(String(500))
    frames_total: Mapped[int]
    frames_valid: Mapped[int]
    valid_fraction: Mapped[float]
    fps: Mapped[float | None]
    backend: Mapped[str | None] = mapped_column(String(64))
    backend_version: Mapped[str | None] = mapped_column(String(64))
    pipeline_version: Mapped[str | None] = mapped_column(String(32))
    warnings: Mapped[dict[str, Any] | None]  # {"items": [...]}
    stats: Mapped[dict[str, Any] | None]  # per-angle median/min/max
    recording: Mapped[Recording] = relationship(back_populates="angle_series")


class ReferenceSet(Base):
    __tablename__ = "reference_sets"
    id: Mapped[int] = mapped_column(primary_key=True)
    version: Mapped[str] = mapped_column(String(64), unique=True)
    status: Mapped[str] = mapped_column(String(16), default=RefStatus.building.value, index=True)
    params: Mapped[dict[str, Any] | None]
    artifact_path: Mapped[str | None] = mapped_column(String(500))
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    error_reason: Mapped[str | None] = mapped_column(Text)
    baseline_b: Mapped[float | None]
    n_subjects: Mapped[int | None]
    n_frames: Mapped[int | None]
    explained_variance: Mapped[dict[str, Any] | None]  # {"ratio": [...]}
    content_hash: Mapped[str | None] = mapped_column(String(64))
    synthetic: Mapped[bool] = mapped_column(default=False)
    created_by_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    activated_at: Mapped[dt.datetime | None]
    members: Mapped[list[ReferenceMember]] = relationship(
        back_populates="reference_set", cascade="all, delete-orphan"
    )


class ReferenceMember(Base):
    __tablename__ = "reference_members"
    id: Mapped[int] = mapped_column(primary_key=True)
    reference_set_id: Mapped[int] = mapped_column(
        ForeignKey("reference_sets.id", ondelete="CASCADE")
    )
    healthy_subject_id: Mapped[int] = mapped_column(
        ForeignKey("healthy_subjects.id", ondelete="CASCADE")
    )
    recording_id: Mapped[int] = mapped_column(ForeignKey("recordings.id", ondelete="CASCADE"))
    reference_set: Mapped[ReferenceSet] = relationship(back_populates="members")
    __table_args__ = (UniqueConstraint("reference_set_id", "recording_id"),)


class Score(Base):
    __tablename__ = "scores"
    id: Mapped[int] = mapped_column(primary_key=True)
    recording_id: Mapped[int] = mapped_column(ForeignKey("recordings.id", ondelete="CASCADE"))
    reference_set_id: Mapped[int] = mapped_column(
        ForeignKey("reference_sets.id", ondelete="CASCADE")
    )
    reference_version: Mapped[str] = mapped_column(String(64))
    scorable: Mapped[bool] = mapped_column(default=True)
    reason: Mapped[str | None] = mapped_column(Text)
    ratio: Mapped[float | None]
    distance_d: Mapped[float | None]
    baseline_b: Mapped[float | None]
    percentile: Mapped[float | None]
    frames_used: Mapped[int | None]
    # per movement phase (issue 13): {"phases": {phase: {score, percentile, healthy_band,
    # reason, ...}}, "reason": why none}; None = scored before per-phase scores existed
    phases: Mapped[dict[str, Any] | None]
    umap_path: Mapped[str | None] = mapped_column(String(500))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    recording: Mapped[Recording] = relationship(back_populates="scores")
    reference_set: Mapped[ReferenceSet] = relationship()
    __table_args__ = (UniqueConstraint("recording_id", "reference_set_id"),)


class JobMarker(Base):
    """A job that is queued and must not be queued twice (a reference's re-score fan-out, one
    recording's re-score): added when sent, deleted when the job starts, ignored once old."""

    __tablename__ = "job_markers"
    key: Mapped[str] = mapped_column(String(100), primary_key=True)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
