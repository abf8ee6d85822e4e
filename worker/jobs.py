"""Job bodies behind the Celery tasks: load by id -> call the pipeline -> call the service ->
set status. Persistence lives in ``app.services``; only ``worker.tasks`` imports this module.

Every job is idempotent: a recording already ``done`` is left alone; otherwise it is redone
from the start, its analysis written to a private folder and swapped in whole, and its result
rows replaced, so a job killed anywhere and run again ends in the same state.
An analysis writes only to the upload it started on (``analyses.current``): a recording deleted
while it runs stops it at its next progress write, and its results are dropped.
Logs name recordings by id only, never patient data.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import replace

from app.config import get_settings
from app.db import session_scope
from app.models import Recording, ReferenceSet
from app.services import analyses, face_privacy, reference_builds, scores
from app.services.analyses import AnalysisJob
from app.services.jobs import DB_OUTAGE_ERRORS
from worker.pipeline import artifacts
from worker.pipeline.analyze_file import analyze_file
from worker.pipeline.errors import PipelineError

log = logging.getLogger(__name__)

# overall progress at the start of each stage
STAGE_START = {"calibrating": 0.0, "pose": 0.05, "kinematics": 0.9, "scoring": 0.95}


class RecordingGoneError(Exception):
    """The recording a job analyses was deleted (or no longer holds its video): stop."""


class ProgressWriter:
    """Writes (status, stage text, fraction) to the recording row, at most twice a second, each
    in its own short transaction so the page sees it while the job runs. Raises
    ``RecordingGoneError`` (through the pipeline) once the job's recording is gone."""

    def __init__(self, job: AnalysisJob, min_interval_s: float = 0.5) -> None:
        self.job = job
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
            still = analyses.set_progress(
                s, job=self.job, status=status, stage=stage, fraction=fraction
            )
            s.commit()
        if not still:
            raise RecordingGoneError(self.job.recording_id)

    def pipeline_callback(self) -> Callable[[str, float], None]:
        """The pipeline's ``progress(stage, fraction)`` mapped onto the row's overall progress."""
        pose_span = STAGE_START["kinematics"] - STAGE_START["pose"]

        def progress(stage: str, frac: float) -> None:
            if stage == "pose":
                overall = STAGE_START["pose"] + frac * pose_span
                self("pose", f"pose {round(frac * 100)} %", overall, force=frac == 0.0)
            elif stage == "kinematics":
                self("pose", "kinematics", STAGE_START["kinematics"], force=True)

        return progress


def run_analysis(recording_id: int) -> str:
    """Analyse one recording end to end, then score it against the active reference; returns
    its final status ("done", "failed", or "missing" when the row is gone or deleted, before
    or while it runs)."""
    with session_scope() as s:
        rec = s.get(Recording, recording_id)
        if rec is None:
            log.warning("recording %s no longer exists", recording_id)
            return "missing"
        if analyses.is_done(rec):
            return "done"
        job = analyses.start(s, recording=rec)
        params = get_settings().analysis_params()
        if rec.person_choice is not None:  # the therapist chose the patient (issue 10)
            params = replace(params, person=rec.person_choice)
        s.commit()
    log.info("recording %s: start", recording_id)
    writer = ProgressWriter(job)
    try:
        analyze_file(
            job.video,
            job.hand,
            job.out_dir,
            params,
            setup=job.setup,
            progress=writer.pipeline_callback(),
        )
    except RecordingGoneError:
        return _dropped(job)
    except PipelineError as exc:
        log.info("recording %s: failed (%s)", recording_id, exc.code)
        if params.person is not None:  # the chosen person could not be measured: say so, and
            # let "retry" go back to the automatic choice rather than fail the same way again
            _forget_person(recording_id)
            reason = (f"{exc.reason} (This was person {params.person + 1}, chosen on the page; "
                      "retry analyses the automatically chosen patient.)")  # fmt: skip
            _fail(job, exc.code, reason)
            return "failed"
        _fail(job, exc.code, exc.reason)
        return "failed"
    except DB_OUTAGE_ERRORS:
        raise  # the task retries with backoff (worker/tasks.py); the row is not failed
    except Exception:
        log.exception("recording %s: internal error", recording_id)
        _fail(job, "internal_error", "The analysis stopped on an internal error; retry.")
        raise
    with session_scope() as s:
        if analyses.store_result(s, job=job, folder=job.out_dir) is None:
            s.rollback()
            return _dropped(job)
        s.commit()
    try:
        job = _blur_video_if_asked(job, writer)
        writer("scoring", "scoring", STAGE_START["scoring"], force=True)
    except RecordingGoneError:
        return _dropped(job)
    with session_scope() as s:
        rec = analyses.current(s, job=job)
        active = scores.active_reference(s) if rec is not None else None
        if rec is not None and active is not None:
            try:
                scores.score(s, recording=rec, reference=active)
                s.commit()
            except Exception:  # the analysis stands; the score can be redone from the page
                s.rollback()
                log.exception("recording %s: scoring failed", recording_id)
            rec = analyses.current(s, job=job)  # locked again: still there?
        if rec is None:
            s.rollback()
            return _dropped(job)
        analyses.finish(s, recording=rec, job=job)
        s.commit()
    log.info("recording %s: done", recording_id)
    return "done"


def _blur_video_if_asked(job: AnalysisJob, writer: ProgressWriter) -> AnalysisJob:
    """The upload asked for a face-blurred copy only: write it, swap it in for the original,
    delete the original (``services.face_privacy``). Returns the job for the video now stored.
    A copy that cannot be made leaves the original, with the reason on the row."""
    with session_scope() as s:
        if not face_privacy.video_blur_wanted(s, job=job):
            return job
    span = STAGE_START["scoring"] - STAGE_START["kinematics"]
    writer("pose", "blurring faces in the video", STAGE_START["kinematics"], force=True)

    def progress(frac: float) -> None:
        writer("pose", f"blurring faces in the video {round(frac * 100)} %",
               STAGE_START["kinematics"] + frac * span)  # fmt: skip

    try:
        part, report = face_privacy.write_blurred_copy(job, get_settings(), progress)
    except RecordingGoneError:
        raise
    except DB_OUTAGE_ERRORS:
        raise
    except Exception as exc:  # the analysis stands; the original is kept and the page says so
        log.exception("recording %s: face-blurred copy failed", job.recording_id)
        with session_scope() as s:
            face_privacy.note_blur_failure(s, job=job, reason=type(exc).__name__)
            s.commit()
        return job
    with session_scope() as s:
        swapped = face_privacy.swap_in_blurred(
            s, job=job, part=part, report=report, settings=get_settings()
        )
        if swapped is None:
            raise RecordingGoneError(job.recording_id)
        new_job, copy, original = swapped
        try:
            s.commit()
        except BaseException:
            copy.unlink(missing_ok=True)
            raise
    original.unlink(missing_ok=True)
    log.info("recording %s: stored video replaced by its face-blurred copy", job.recording_id)
    writer.job = new_job
    return new_job


def _forget_person(recording_id: int) -> None:
    with session_scope() as s:
        rec = s.get(Recording, recording_id)
        if rec is not None:
            rec.person_choice = None
            s.commit()


def _fail(job: AnalysisJob, code: str, reason: str) -> None:
    with session_scope() as s:
        analyses.fail(s, job=job, code=code, reason=reason)
        s.commit()


def _dropped(job: AnalysisJob) -> str:
    """The job's recording went away while it ran: nothing was stored. A soft-deleted one keeps
    its files until it is purged; a purged one must not get an analysis folder back."""
    log.info("recording %s: deleted while analysed; results dropped", job.recording_id)
    with session_scope() as s:
        purged = not analyses.exists(s, recording_id=job.recording_id)
    if purged:
        artifacts.remove_analysis(job.out_dir)
    return "missing"


def run_scoring(recording_id: int, reference_set_id: int) -> str:
    """Score one analysed recording against one reference version (replaces an earlier score)."""
    with session_scope() as s:
        rec = s.get(Recording, recording_id)
        ref = s.get(ReferenceSet, reference_set_id)
        if rec is None or ref is None:
            return "skipped"
        outcome = scores.score(s, recording=rec, reference=ref)
        s.commit()
    return outcome


def scorable_recording_ids() -> list[int]:
    with session_scope() as s:
        return scores.scorable_recording_ids(s)


def run_reference_build(reference_set_id: int) -> str:
    """Build a reference version from its member recordings; status building -> ready."""
    with session_scope() as s:
        row = s.get(ReferenceSet, reference_set_id)
        if row is None:
            return "missing"
        if reference_builds.is_built(row):
            return row.status
        reference_builds.start(s, row=row)
        s.commit()
        try:
            build = reference_builds.inputs(s, row=row)
            s.commit()  # no transaction held through the slow part
            model = reference_builds.compute(build, _build_progress(reference_set_id))
            reference_builds.store(s, row=row, build=build, model=model)
            s.commit()
        except Exception as exc:
            log.exception("reference %s: build failed", reference_set_id)
            s.rollback()
            reference_builds.fail(s, row=row, reason=str(exc))
            s.commit()
            return "failed"
    return "ready"


def _build_progress(reference_set_id: int) -> Callable[[str, float], None]:
    spans = {"features": (0.0, 0.2), "baseline": (0.2, 0.6), "umap": (0.6, 0.98)}

    def progress(stage: str, frac: float) -> None:
        lo, hi = spans.get(stage, (1.0, 1.0))
        with session_scope() as s:
            reference_builds.set_progress(
                s, reference_set_id=reference_set_id, fraction=lo + (hi - lo) * float(frac)
            )
            s.commit()

    return progress
