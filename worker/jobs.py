"""Job bodies behind the Celery tasks: load rows by id, call the pipeline, store results.

Every job is idempotent: a recording already ``done`` is left alone; otherwise it is redone
from the start, its analysis written to a fresh folder and swapped in atomically, and its
result rows replaced, so a job killed anywhere and run again ends in the same state.
Logs name recordings by id only, never patient data.
"""

from __future__ import annotations

import logging
import os
import shutil
import threading
import time
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import select

from app.config import get_settings
from app.db import session_scope
from app.models import (
    AngleSeries,
    Calibration,
    CameraSetup,
    Recording,
    ReferenceMember,
    ReferenceSet,
    RefStatus,
    Score,
    Status,
    utcnow,
)

log = logging.getLogger(__name__)

# overall progress at the start of each stage
STAGE_START = {"calibrating": 0.0, "pose": 0.05, "kinematics": 0.9, "scoring": 0.95}
HEALTHY_ANGLES = "healthy_angles.npz"


class ProgressWriter:
    """Writes (status, stage text, fraction) to the recording row, at most twice a second."""

    def __init__(self, recording_id: int, min_interval_s: float = 0.5) -> None:
        self.recording_id = recording_id
        self.min_interval_s = min_interval_s
        self._last = 0.0
        self._lock = threading.Lock()

    def __call__(self, status: str, stage: str, fraction: float, *, force: bool = False) -> None:
        now = time.monotonic()
        with self._lock:
            if not force and now - self._last < self.min_interval_s:
                return
            self._last = now
        with session_scope() as s:
            rec = s.get(Recording, self.recording_id)
            if rec is None or rec.status in (Status.done.value, Status.failed.value):
                return
            rec.status, rec.stage, rec.progress = status, stage, float(fraction)
            s.commit()

    def pipeline_callback(self) -> Callable[[str, float], None]:
        def progress(stage: str, frac: float) -> None:
            if stage == "pose":
                overall = STAGE_START["pose"] + frac * (STAGE_START["kinematics"] - 0.05)
                self("pose", f"pose {round(frac * 100)} %", overall)
            elif stage == "kinematics":
                self("pose", "kinematics", STAGE_START["kinematics"], force=True)

        return progress


def _analysis_params() -> Any:
    return get_settings().analysis_params()


def calibrate(path: Path, info: Any, setup: Any = None) -> Any:
    """The calibration stage: a saved camera setup when given, else the automatic method.

    ``setup`` is a ``calibration.setups.CameraSetup``; a setup that does not fit this recording
    (another frame shape) falls back to the automatic method. Any failure means uncalibrated.
    """
    from worker.pipeline.analysis import Calibration as Cal

    try:
        from worker.pipeline.calibration import calibrate_automatically, calibrate_video
    except ImportError:
        return Cal(pitch_deg=None)
    if setup is not None:
        try:
            return calibrate_video(path, info, "setup", setup=setup)
        except Exception as exc:
            log.warning("camera setup not applicable (%s); calibrating automatically",
                        type(exc).__name__)  # fmt: skip
    try:
        return calibrate_automatically(path, info)
    except Exception as exc:  # calibration failing must not lose the recording
        log.warning("calibration failed (%s); continuing uncalibrated", type(exc).__name__)
        return Cal(pitch_deg=None)


def camera_setup_of(row: CameraSetup | None) -> Any:
    """The pipeline's ``CameraSetup`` for a stored row (None for None)."""
    if row is None:
        return None
    from worker.pipeline.calibration.setups import CameraSetup as PipelineSetup

    size = (row.image_width, row.image_height) if row.image_width and row.image_height else None
    return PipelineSetup(
        name=row.name,
        pitch_deg=row.pitch_deg,
        roll_deg=row.roll_deg,
        method=row.method,
        confidence=row.confidence,
        image_size=size,
        focal_px=row.focal_px,
        source=row.source or "",
        created=row.created_at.isoformat(timespec="seconds") if row.created_at else "",
    )


CALIBRATION_FRAME = "calibration_frame.jpg"


def calibration_frame(path: Path, info: Any, cal: Any) -> np.ndarray | None:
    """The frame (H, W, 3) RGB the calibration looked at (its best frame; else the first)."""
    from worker.pipeline.calibration import read_frame

    index = int(cal.details.get("best_frame", 0) or 0)
    try:
        return read_frame(path, info, index)[0][1]
    except Exception as exc:
        log.warning("calibration frame %d unreadable (%s)", index, type(exc).__name__)
        return None


def write_calibration_frame(rgb: np.ndarray, folder: Path) -> Path:
    """Save the calibration frame as a JPEG at its own size (clicked corners are in its pixels)."""
    import cv2

    out = folder / CALIBRATION_FRAME
    tmp = out.with_suffix(".tmp.jpg")
    cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 90])
    os.replace(tmp, out)
    return out


def _fail(recording_id: int, code: str, reason: str) -> None:
    with session_scope() as s:
        rec = s.get(Recording, recording_id)
        if rec is None:
            return
        rec.status, rec.error_code, rec.error_reason = Status.failed.value, code, reason
        rec.finished_at = utcnow()
        s.commit()


def run_analysis(recording_id: int) -> str:
    """Analyse one recording end to end; returns its final status."""
    from worker.pipeline import analysis, artifacts, video
    from worker.pipeline.errors import PipelineError

    settings = get_settings()
    with session_scope() as s:
        rec = s.get(Recording, recording_id)
        if rec is None:
            log.warning("recording %s no longer exists", recording_id)
            return "missing"
        if rec.status == Status.done.value:
            return "done"
        rec.status, rec.stage, rec.progress = Status.calibrating.value, "calibrating", 0.0
        rec.error_code = rec.error_reason = None
        rec.attempts += 1
        rec.started_at = utcnow()
        video_path = settings.media_root / (rec.video_path or "")
        hand: Any = rec.hand
        setup = camera_setup_of(rec.camera_setup)
        s.commit()
    log.info("recording %s: start", recording_id)
    writer = ProgressWriter(recording_id)
    final_dir = settings.media_root / "analyses" / str(recording_id)
    work_dir = final_dir.with_name(f"{recording_id}.tmp-{os.getpid()}-{threading.get_ident()}")
    try:
        params = _analysis_params()
        info = video.probe(video_path, params.video)
        cal = calibrate(video_path, info, setup)
        frame = calibration_frame(video_path, info, cal)
        writer("pose", "pose 0 %", STAGE_START["pose"], force=True)
        result = analysis.analyze(video_path, hand, params, cal, writer.pipeline_callback())
        shutil.rmtree(work_dir, ignore_errors=True)
        artifacts.write_analysis(result, work_dir)
        if frame is not None:
            write_calibration_frame(frame, work_dir)
        if final_dir.exists():
            shutil.rmtree(final_dir)
        os.replace(work_dir, final_dir)
    except PipelineError as exc:
        shutil.rmtree(work_dir, ignore_errors=True)
        log.info("recording %s: failed (%s)", recording_id, exc.code)
        _fail(recording_id, exc.code, exc.reason)
        return "failed"
    except Exception:
        shutil.rmtree(work_dir, ignore_errors=True)
        log.exception("recording %s: internal error", recording_id)
        _fail(recording_id, "internal_error", "The analysis stopped on an internal error; retry.")
        raise
    store_analysis(recording_id, final_dir)
    writer("scoring", "scoring", STAGE_START["scoring"], force=True)
    active = active_reference_id()
    if active is not None:
        try:
            run_scoring(recording_id, active)
        except Exception:
            log.exception("recording %s: scoring failed", recording_id)
    with session_scope() as s:
        rec = s.get(Recording, recording_id)
        if rec is not None:
            rec.status, rec.stage, rec.progress = Status.done.value, "done", 1.0
            rec.finished_at = utcnow()
            s.commit()
    log.info("recording %s: done", recording_id)
    return "done"


def store_analysis(recording_id: int, folder: Path) -> None:
    """Replace the recording's Calibration and AngleSeries rows from an analysis folder."""
    with session_scope() as s:
        rec = s.get(Recording, recording_id)
        if rec is None:
            return
        apply_summary(s, recording=rec, folder=folder)
        s.commit()


def apply_summary(session: Any, *, recording: Recording, folder: Path) -> None:
    """Copy an analysis folder's summary into the recording's rows (the caller commits)."""
    from worker.pipeline import artifacts

    summary = artifacts.read_summary(folder)
    settings = get_settings()
    rec = recording
    cal = summary.get("calibration", {})
    frames = summary.get("frames", {})
    backend = summary.get("backend", {})
    details = {k: v for k, v in cal.items() if k not in ("pitch_deg", "roll_deg", "method")}
    if rec.calibration is None:
        rec.calibration = Calibration(method=str(cal.get("method", "uncalibrated")))
    rec.calibration.method = str(cal.get("method", "uncalibrated"))
    rec.calibration.pitch_deg = cal.get("pitch_deg")
    rec.calibration.roll_deg = cal.get("roll_deg")
    rec.calibration.confidence = cal.get("confidence")
    rec.calibration.details = details
    try:
        rel = str(folder.resolve().relative_to(settings.media_root))
    except ValueError:
        rel = str(folder.resolve())
    values = {
        "artifact_dir": rel,
        "frames_total": int(frames.get("total", 0)),
        "frames_valid": int(frames.get("valid", 0)),
        "valid_fraction": float(frames.get("valid_fraction", 0.0)),
        "fps": frames.get("fps"),
        "backend": backend.get("name"),
        "backend_version": backend.get("version"),
        "pipeline_version": summary.get("versions", {}).get("bbt-vision"),
        "warnings": {"items": list(summary.get("warnings", []))},
        "stats": summary.get("angles"),
    }
    if rec.angle_series is None:
        rec.angle_series = AngleSeries(**values)
    else:
        for k, v in values.items():
            setattr(rec.angle_series, k, v)
    rec.artifact_dir = rel
    if summary.get("media") and not rec.media:
        rec.media = summary["media"]


def active_reference_id() -> int | None:
    with session_scope() as s:
        return s.scalar(
            select(ReferenceSet.id).where(ReferenceSet.status == RefStatus.active.value)
        )


def media_path(rel: str) -> Path:
    p = Path(rel)
    return p if p.is_absolute() else get_settings().media_root / p


@lru_cache(maxsize=4)
def _load_reference_cached(path: str, _mtime: float) -> Any:
    from worker.pipeline import reference

    return reference.load_reference(path)


def load_reference(path: str | Path) -> Any:
    p = media_path(str(path))
    return _load_reference_cached(str(p), p.stat().st_mtime if p.exists() else 0.0)


def run_scoring(recording_id: int, reference_set_id: int) -> str:
    """Score one analysed recording against one reference version (replaces an earlier score)."""
    from worker.pipeline import artifacts, scoring

    with session_scope() as s:
        rec = s.get(Recording, recording_id)
        ref_row = s.get(ReferenceSet, reference_set_id)
        if rec is None or ref_row is None or rec.artifact_dir is None or not ref_row.artifact_path:
            return "skipped"
        folder = media_path(rec.artifact_dir)
        ref_path = ref_row.artifact_path
        version = ref_row.version
    ref = load_reference(ref_path)
    table = artifacts.read_angles(folder)
    result = scoring.score_recording(table, ref)
    umap_file = folder / f"umap-{version}.npz"
    if result.scorable and result.umap is not None:
        np.savez_compressed(
            umap_file,
            umap=np.asarray(result.umap, dtype=np.float32),
            frame_index=np.asarray(result.frame_index),
        )
    with session_scope() as s:
        score = s.scalar(
            select(Score).where(
                Score.recording_id == recording_id, Score.reference_set_id == reference_set_id
            )
        )
        if score is None:
            score = Score(recording_id=recording_id, reference_set_id=reference_set_id)
            s.add(score)
        score.reference_version = str(result.reference_version or version)
        score.scorable = bool(result.scorable)
        score.reason = result.reason
        score.ratio = _f(result.score)
        score.distance_d = _f(result.D)
        score.baseline_b = _f(result.B)
        score.percentile = _f(result.percentile)
        score.frames_used = int(result.frames_used) if result.frames_used is not None else None
        score.umap_path = (
            str(umap_file.relative_to(get_settings().media_root))
            if (umap_file.exists() and umap_file.is_relative_to(get_settings().media_root))
            else (str(umap_file) if umap_file.exists() else None)
        )
        score.created_at = utcnow()
        s.commit()
    return "scored" if result.scorable else "unscorable"


def _f(x: Any) -> float | None:
    if x is None:
        return None
    v = float(x)
    return v if np.isfinite(v) else None


def scorable_recording_ids() -> list[int]:
    with session_scope() as s:
        q = select(Recording.id).where(
            Recording.visit_id.is_not(None),
            Recording.status == Status.done.value,
            Recording.artifact_dir.is_not(None),
        )
        return list(s.scalars(q))


def run_reference_build(reference_set_id: int) -> str:
    """Build a reference version from its member recordings; status building -> ready."""
    from worker.pipeline import artifacts, reference

    settings = get_settings()
    with session_scope() as s:
        row = s.get(ReferenceSet, reference_set_id)
        if row is None:
            return "missing"
        if row.status in (RefStatus.ready.value, RefStatus.active.value):
            return row.status
        row.status, row.progress, row.error_reason = RefStatus.building.value, 0.0, None
        members = []
        for m in row.members:
            rec = s.get(Recording, m.recording_id)
            subj = rec.healthy_subject if rec is not None else None
            code = subj.code if subj is not None else f"H{m.healthy_subject_id}"
            members.append((code, m.recording_id, rec))
        version = row.version
        params_dict = dict(row.params or {})
        s.commit()

    spans = {"features": (0.0, 0.2), "baseline": (0.2, 0.6), "umap": (0.6, 0.98)}

    def progress(stage: str, frac: float) -> None:
        lo, hi = spans.get(stage, (1.0, 1.0))
        frac = lo + (hi - lo) * float(frac)
        with session_scope() as s2:
            r = s2.get(ReferenceSet, reference_set_id)
            if r is not None:
                r.progress = float(frac)
                s2.commit()

    try:
        pairs = []
        for subject_id, rec_id, rec in members:
            if rec is None or rec.artifact_dir is None:
                raise ValueError(f"healthy recording #{rec_id} has not been analysed")
            table = artifacts.read_angles(media_path(rec.artifact_dir))
            member = reference.ReferenceMember(subject_id, str(rec_id), synthetic=rec.synthetic)
            pairs.append((member, table))
        if not pairs:
            raise ValueError("no healthy recordings selected")
        known = set(getattr(reference.ReferenceParams, "__dataclass_fields__", {}))
        params = reference.ReferenceParams(**{k: v for k, v in params_dict.items() if k in known})
        ref = reference.build_reference(pairs, params, progress, version)
        out_dir = settings.media_root / "references" / version
        out_dir.mkdir(parents=True, exist_ok=True)
        reference.save_reference(ref, out_dir / "reference")
        save_healthy_angles(out_dir / HEALTHY_ANGLES, [t for _, t in pairs])
    except Exception as exc:
        log.exception("reference %s: build failed", reference_set_id)
        with session_scope() as s:
            row = s.get(ReferenceSet, reference_set_id)
            if row is not None:
                row.status, row.error_reason = RefStatus.failed.value, str(exc)[:500]
                s.commit()
        return "failed"
    with session_scope() as s:
        row = s.get(ReferenceSet, reference_set_id)
        if row is None:
            return "missing"
        row.artifact_path = str((out_dir / "reference").relative_to(settings.media_root))
        row.status, row.progress = RefStatus.ready.value, 1.0
        row.baseline_b = _f(ref.B)
        ratio = getattr(ref, "explained_variance_ratio", ref.explained_variance)
        ev = np.asarray(ratio, dtype=float).ravel().tolist()
        row.explained_variance = {"ratio": [round(v, 5) for v in ev]}
        row.n_subjects = len({m for m, _, _ in members})
        row.n_frames = len(np.asarray(ref.healthy_umap))
        row.content_hash = str(ref.content_hash)
        row.synthetic = bool(getattr(ref, "synthetic", False)) or row.synthetic
        s.commit()
    return "ready"


def save_healthy_angles(path: Path, tables: list[Any], max_frames: int = 20000) -> None:
    """A subsample of the healthy set's raw angles, for the report's distributions."""
    vals = [t.values[t.valid] for t in tables if len(t.values)]
    allv = np.concatenate(vals) if vals else np.zeros((0, 18))
    if len(allv) > max_frames:
        idx = np.random.default_rng(0).choice(len(allv), max_frames, replace=False)
        allv = allv[np.sort(idx)]
    np.savez_compressed(path, values=allv.astype(np.float32))


def reference_members_for(session: Any, *, reference_set_id: int) -> list[ReferenceMember]:
    q = select(ReferenceMember).where(ReferenceMember.reference_set_id == reference_set_id)
    return list(session.scalars(q))


RUNNING = (Status.calibrating.value, Status.pose.value, Status.scoring.value)


def requeue_orphans() -> list[int]:
    """Send again the analysis of every recording left in a running state; returns their ids."""
    from worker.tasks import analyze_recording

    settings = get_settings()
    with session_scope() as s:
        ids = list(s.scalars(select(Recording.id).where(Recording.status.in_(RUNNING))))
        for rid in ids:
            rec = s.get(Recording, rid)
            if rec is not None:
                rec.status, rec.stage, rec.progress = Status.queued.value, "requeued", 0.0
        s.commit()
    for rid in ids:
        analyze_recording.apply_async(args=(rid,), queue=settings.queue("default"))
    if ids:
        log.info("requeued %d interrupted recording(s)", len(ids))
    return ids
