"""Building a healthy reference version from its member recordings, and storing it.

A build is three steps so that a job can commit between them and the slow middle one holds no
transaction: ``inputs`` (read the members' angles), ``compute`` (the pipeline: PCA, baseline,
UMAP; no database), ``store`` (files under the version's folder, then the row). ``build_now``
runs the three in one session, for callers without a queue (the demo, tests).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np
from sqlalchemy.orm import Session

from app import storage
from app.models import Recording, ReferenceSet, RefStatus
from worker.pipeline import artifacts, reference
from worker.pipeline.artifacts import AngleTable
from worker.pipeline.filtering import FilterParams

Progress = Callable[[str, float], None]


@dataclass(frozen=True)
class BuildInputs:
    """The member recordings' angle tables, with the subject each belongs to, the filter
    settings they share and each one's movement-phase labels (None: no movement.json)."""

    pairs: list[tuple[reference.MemberRecording, AngleTable]]
    params: reference.ReferenceParams
    version: str
    n_subjects: int
    filtering: FilterParams | None = None
    phases: list[np.ndarray | None] | None = None


def is_built(row: ReferenceSet) -> bool:
    return row.status in (RefStatus.ready.value, RefStatus.active.value)


def start(session: Session, *, row: ReferenceSet) -> None:
    row.status, row.progress, row.error_reason = RefStatus.building.value, 0.0, None


def inputs(session: Session, *, row: ReferenceSet) -> BuildInputs:
    """Read every member's angles, filter settings (summary.json) and phase labels
    (movement.json).

    Raises:
        ValueError: a member has not been analysed, or there are no members.
        ReferenceBuildError: the members were analysed with different filter settings.
    """
    pairs = []
    summaries = []
    phases: list[np.ndarray | None] = []
    for m in row.members:
        rec = session.get(Recording, m.recording_id)
        if rec is None or rec.artifact_dir is None:
            raise ValueError(f"healthy recording #{m.recording_id} has not been analysed")
        subject = rec.healthy_subject.code if rec.healthy_subject else f"H{m.healthy_subject_id}"
        member = reference.MemberRecording(subject, str(rec.id), synthetic=rec.synthetic)
        folder = storage.media_path(rec.artifact_dir)
        table = artifacts.read_angles(folder)
        pairs.append((member, table))
        has_summary = (folder / artifacts.SUMMARY_JSON).is_file()
        summaries.append(artifacts.read_summary(folder) if has_summary else {})
        phases.append(reference.read_phase_labels(folder, table.times_s))
    if not pairs:
        raise ValueError("no healthy recordings selected")
    known = {f.name for f in fields(reference.ReferenceParams)}
    given = {k: v for k, v in (row.params or {}).items() if k in known}
    params = reference.ReferenceParams(**given)
    subjects = {m.subject_id for m, _ in pairs}
    filtering = reference.common_filtering(summaries)
    return BuildInputs(pairs, params, row.version, len(subjects), filtering, phases)


def compute(build: BuildInputs, progress: Progress | None = None) -> reference.Reference:
    """The pipeline's reference build (the slow part: minutes for a large set)."""
    return reference.build_reference(
        build.pairs,
        build.params,
        progress,
        build.version,
        filtering=build.filtering,
        phases=build.phases,
    )


def store(
    session: Session, *, row: ReferenceSet, build: BuildInputs, model: reference.Reference
) -> None:
    """Write the reference file and its healthy-angle sample, then fill in the row (ready)."""
    out_dir = storage.reference_dir(build.version)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / storage.REFERENCE_FILE
    reference.save_reference(model, path)
    # the sample the file carries (the frames the build kept), so both give the same boxes
    if model.healthy_angle_sample is not None:
        reference.write_healthy_angles(
            out_dir / reference.HEALTHY_ANGLES, model.healthy_angle_sample
        )
    else:
        reference.save_healthy_angles(
            out_dir / reference.HEALTHY_ANGLES, [t for _, t in build.pairs]
        )
    row.artifact_path = storage.stored_path(path)
    row.status, row.progress = RefStatus.ready.value, 1.0
    row.baseline_b = float(model.B) if np.isfinite(model.B) else None
    ratio = np.asarray(model.explained_variance_ratio, dtype=float).ravel().tolist()
    row.explained_variance = {"ratio": [round(v, 5) for v in ratio]}
    row.n_subjects = build.n_subjects
    row.n_frames = len(np.asarray(model.healthy_umap))
    row.content_hash = str(model.content_hash)
    row.synthetic = bool(model.synthetic) or row.synthetic


def fail(session: Session, *, row: ReferenceSet, reason: str) -> None:
    row.status, row.error_reason = RefStatus.failed.value, reason[:500]


def set_progress(session: Session, *, reference_set_id: int, fraction: float) -> None:
    row = session.get(ReferenceSet, reference_set_id)
    if row is not None:
        row.progress = float(fraction)


def build_now(session: Session, *, row: ReferenceSet) -> None:
    """All of a build in the caller's session (not committed). Raises what ``inputs`` raises."""
    start(session, row=row)
    build = inputs(session, row=row)
    store(session, row=row, build=build, model=compute(build))
