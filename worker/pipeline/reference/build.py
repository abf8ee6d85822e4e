"""Building a healthy reference version from healthy recordings' angle tables (DESIGN §3.5).

Steps, in order: keep each recording's valid frames; fit the finger PCA and make the 13-value
features (``pca``); leave-subject-out k-NN distances and B (``baseline``), and the same within
each movement phase when labels are given (``phases``); fit UMAP on an evenly strided subsample
(``worker.pipeline.embedding``); hash it all (``fileformat``).
"""

from __future__ import annotations

import datetime as dt
import hashlib
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from worker.pipeline import embedding
from worker.pipeline.artifacts import AngleTable
from worker.pipeline.errors import ReferenceBuildError
from worker.pipeline.filtering import FilterParams, settings_of
from worker.pipeline.kinematics import N_ANGLES, N_FINGER
from worker.pipeline.reference.baseline import healthy_baseline, leave_subject_out_distances
from worker.pipeline.reference.fileformat import angle_sample, assemble, content_hash, metadata
from worker.pipeline.reference.knn import nn_index
from worker.pipeline.reference.model import MemberRecording, Progress, Reference, ReferenceParams
from worker.pipeline.reference.pca import fit_pca, project
from worker.pipeline.reference.phases import NONE, phase_distances

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class _HealthyFrames:
    """The valid frames of the recordings kept, concatenated in member order.

    Attributes:
        kept: the members used; excluded: (recording_id, reason) of those left out.
        values: (N, 18) degrees; frame_index: (N,) frame number in its recording.
        subject: (N,) int index into ``subjects``; recording: (N,) int index into ``kept``.
        subjects: the distinct subject ids, sorted.
        phase: (N,) int8 phase codes (``phases.PHASE_CODES``, -1 none), or None when built
            without labels.
    """

    kept: tuple[MemberRecording, ...]
    excluded: tuple[tuple[str, str], ...]
    values: np.ndarray
    frame_index: np.ndarray
    subject: np.ndarray
    recording: np.ndarray
    subjects: tuple[str, ...]
    phase: np.ndarray | None = None


def _healthy_frames(
    members: Sequence[tuple[MemberRecording, AngleTable]],
    params: ReferenceParams,
    phases: Sequence[np.ndarray | None] | None = None,
) -> _HealthyFrames:
    if phases is not None and len(phases) != len(members):
        raise ValueError(f"phases: {len(phases)} label arrays for {len(members)} members")
    seen: set[str] = set()
    kept: list[MemberRecording] = []
    excluded: list[tuple[str, str]] = []
    rows: list[np.ndarray] = []
    frame_idx: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    for n, (member, table) in enumerate(members):
        if member.recording_id in seen:
            raise ReferenceBuildError(f"Recording {member.recording_id!r} is listed twice.")
        seen.add(member.recording_id)
        values = np.asarray(table.values, dtype=float)
        if values.ndim != 2 or values.shape[1] != N_ANGLES:
            raise ReferenceBuildError(
                f"Recording {member.recording_id!r}: angles must be (T, {N_ANGLES}), "
                f"got {values.shape}."
            )
        ok = np.asarray(table.valid, dtype=bool) & np.isfinite(values).all(axis=1)
        if ok.sum() < params.min_valid_frames:
            why = f"only {int(ok.sum())} valid frames (need {params.min_valid_frames})"
            log.warning("reference: leaving out %s: %s", member.recording_id, why)
            excluded.append((member.recording_id, why))
            continue
        kept.append(member)
        rows.append(values[ok])
        frame_idx.append(np.flatnonzero(ok))
        if phases is not None:
            labels.append(_member_labels(phases[n], len(values), member)[ok])
    subjects = tuple(sorted({m.subject_id for m in kept}))
    if len(subjects) < 2:
        raise ReferenceBuildError(
            f"A reference needs usable healthy recordings of at least 2 subjects; got "
            f"{len(subjects)} (of {len(members)} recordings given)."
        )
    code = {s: i for i, s in enumerate(subjects)}
    values = np.concatenate(rows)
    subject = np.concatenate(
        [np.full(len(r), code[m.subject_id]) for m, r in zip(kept, rows, strict=True)]
    )
    recording = np.concatenate([np.full(len(r), i) for i, r in enumerate(rows)])
    counts = np.bincount(subject)
    if len(values) - counts.max() < params.k or len(values) < params.n_components + 1:
        raise ReferenceBuildError(
            f"Too few healthy frames ({len(values)}) for k = {params.k} neighbours of other "
            "subjects; add healthy recordings."
        )
    return _HealthyFrames(
        tuple(kept), tuple(excluded), values, np.concatenate(frame_idx), subject, recording,
        subjects, np.concatenate(labels) if phases is not None else None,
    )  # fmt: skip


def _member_labels(labels: np.ndarray | None, n: int, member: MemberRecording) -> np.ndarray:
    """(n,) int8 phase codes of one member's angle-table rows; all NONE without labels."""
    if labels is None:
        return np.full(n, NONE, dtype=np.int8)
    out = np.asarray(labels, dtype=np.int8)
    if out.shape != (n,):
        raise ValueError(
            f"Recording {member.recording_id!r}: {out.shape} phase labels for {n} angle rows"
        )
    return out


def common_filtering(summaries: Sequence[Mapping[str, Any]]) -> FilterParams:
    """The filter settings all members' angles share, from their summary.json dicts (a summary
    from before filtering existed reads as UNFILTERED); pass it to ``build_reference``.

    Raises:
        ReferenceBuildError: no members, or members analysed with different settings.
    """
    found = {settings_of(s) for s in summaries}
    if not found:
        raise ReferenceBuildError("No healthy recordings given.")
    if len(found) > 1:
        raise ReferenceBuildError(
            f"The {len(summaries)} healthy recordings were analysed with {len(found)} different "
            "filter settings; re-analyse the older ones so that every member is filtered alike."
        )
    return found.pop()


def umap_fit_rows(n: int, max_frames: int) -> np.ndarray:
    """(M,) rows of n healthy frames UMAP is fitted on: all, or max_frames evenly strided.

    Strided rather than random so every recording and every phase of its cycles is present.
    """
    if max_frames <= 0 or n <= max_frames:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_frames).round().astype(np.int64))


def _software_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("bbt-vision")
    except PackageNotFoundError:
        return "unknown"


def build_reference(
    members: Sequence[tuple[MemberRecording, AngleTable]],
    params: ReferenceParams | None = None,
    progress: Progress | None = None,
    version: str | None = None,
    filtering: FilterParams | None = None,
    phases: Sequence[np.ndarray | None] | None = None,
) -> Reference:
    """Build a healthy reference version from healthy recordings' angle tables.

    Args:
        members: (member, angles) per healthy recording; angles.values is (T, 18) degrees.
            A recording with fewer than ``params.min_valid_frames`` valid frames is left out
            (listed in ``Reference.excluded``).
        params: build parameters.
        progress: called as progress(stage, fraction), stages "features", "baseline", "umap",
            "done".
        version: the version name; default "ref-<UTC time>-<hash prefix of the members>".
        filtering: the filter settings the members' angles were computed with (stored; a
            recording is only scored with the same); default the current ``FilterParams()``.
            ``common_filtering(summaries)`` reads them from the members' summary.json.
        phases: one (T_i,) int8 phase-label array per member (over its angle-table rows:
            ``phases.read_phase_labels(folder, table.times_s)`` reads movement.json), None for
            a member without movement analysis (its frames get no phase). None (default) =
            no labels stored: the reference gives no per-phase scores.

    Returns:
        The Reference (not yet saved: see ``save_reference``).

    Raises:
        ReferenceBuildError: duplicate recording ids, fewer than 2 subjects, too few frames.
    """
    params = params or ReferenceParams()
    if progress:
        progress("features", 0.0)
    h = _healthy_frames(members, params, phases)
    pca = fit_pca(h.values[:, :N_FINGER], params.n_components)
    feats = project(h.values, pca.mean, pca.components)
    log.info(
        "reference: %d recordings, %d subjects, %d frames; %d PCs explain %.1f%% of finger "
        "variance", len(h.kept), len(h.subjects), len(feats), params.n_components,
        100 * pca.explained_variance_ratio.sum(),
    )  # fmt: skip
    if progress:
        progress("baseline", 0.0)
    dist = leave_subject_out_distances(feats, h.subject, params.k, progress)
    B, healthy_scores = healthy_baseline(dist, h.recording, len(h.kept))
    # Per-phase baselines (issue 13): the same leave-subject-out distance within each phase.
    phase_dist = None if h.phase is None else phase_distances(feats, h.subject, h.phase, params.k)
    if progress:
        progress("umap", 0.0)
    fit_rows = umap_fit_rows(len(feats), params.umap_max_frames)
    coords, ab = embedding.fit(
        feats[fit_rows],
        n_neighbors=params.umap_neighbors,
        min_dist=params.umap_min_dist,
        seed=params.seed,
        make_index=nn_index,
    )
    if progress:
        progress("umap", 1.0)
    created = dt.datetime.now(dt.UTC).replace(microsecond=0)
    if version is None:
        ids = hashlib.sha256("\n".join(m.recording_id for m in h.kept).encode()).hexdigest()
        version = f"ref-{created:%Y%m%d-%H%M%S}-{ids[:6]}"
    arrays = {
        "pca_mean": pca.mean,
        "pca_components": pca.components,
        "explained_variance": pca.explained_variance,
        "explained_variance_ratio": pca.explained_variance_ratio,
        "healthy_features": feats,
        "healthy_subject": h.subject.astype(np.int32),
        "healthy_recording": h.recording.astype(np.int32),
        "healthy_frame_index": h.frame_index.astype(np.int32),
        "healthy_frame_distance": dist,
        "healthy_scores": healthy_scores,
        "umap_fit_rows": fit_rows.astype(np.int64),
        "healthy_umap": coords,
        "umap_ab": ab,
        # raw angles for the report's healthy boxes (fingers are exact only here)
        "healthy_angle_sample": angle_sample(h.values),
    }
    if h.phase is not None and phase_dist is not None:
        arrays.update(healthy_phase=h.phase, healthy_phase_distance=phase_dist)
    meta = metadata(
        version=version,
        params=params,
        members=h.kept,
        excluded=h.excluded,
        B=B,
        subjects=h.subjects,
        created_at=created.isoformat(),
        software_version=_software_version(),
        synthetic=any(m.synthetic for m in h.kept),
        filtering=(filtering or FilterParams()).as_dict(),
    )
    ref = assemble(meta, arrays, content_hash(meta, arrays))
    if progress:
        progress("done", 1.0)
    return ref
