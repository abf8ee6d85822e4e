"""Building a healthy reference version from healthy recordings' angle tables (DESIGN §3.5).

Steps, in order: keep each recording's valid frames; fit the finger PCA and make the 13-value
features (``pca``); leave-subject-out k-NN distances and B (``baseline``); fit UMAP on an evenly
strided subsample (``worker.pipeline.embedding``); hash it all (``fileformat``).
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
from worker.pipeline.reference.fileformat import assemble, content_hash, metadata
from worker.pipeline.reference.knn import nn_index
from worker.pipeline.reference.model import MemberRecording, Progress, Reference, ReferenceParams
from worker.pipeline.reference.pca import fit_pca, project

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class _HealthyFrames:
    """The valid frames of the recordings kept, concatenated in member order.

    Attributes:
        kept: the members used; excluded: (recording_id, reason) of those left out.
        values: (N, 18) degrees; frame_index: (N,) frame number in its recording.
        subject: (N,) int index into ``subjects``; recording: (N,) int index into ``kept``.
        subjects: the distinct subject ids, sorted.
    """

    kept: tuple[MemberRecording, ...]
    excluded: tuple[tuple[str, str], ...]
    values: np.ndarray
    frame_index: np.ndarray
    subject: np.ndarray
    recording: np.ndarray
    subjects: tuple[str, ...]


def _healthy_frames(
    members: Sequence[tuple[MemberRecording, AngleTable]], params: ReferenceParams
) -> _HealthyFrames:
    seen: set[str] = set()
    kept: list[MemberRecording] = []
    excluded: list[tuple[str, str]] = []
    rows: list[np.ndarray] = []
    frame_idx: list[np.ndarray] = []
    for member, table in members:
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
        subjects,
    )  # fmt: skip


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

    Returns:
        The Reference (not yet saved: see ``save_reference``).

    Raises:
        ReferenceBuildError: duplicate recording ids, fewer than 2 subjects, too few frames.
    """
    params = params or ReferenceParams()
    if progress:
        progress("features", 0.0)
    h = _healthy_frames(members, params)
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
    }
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
