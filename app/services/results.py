"""What the recording page, the patient report and a reference's page show.

Each view takes the caller's session, gathers rows and cached artifact files
(``artifact_cache``) and hands arrays to the pure figure builders (``app.figures``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload

from app import figures
from app.config import Settings
from app.models import Patient, Recording, ReferenceSet, RefStatus, Score, Status, Visit
from app.services import artifact_cache as cache
from app.services.calibration import calibration_view
from app.services.progress import is_stale

REPORT_UMAP_POINTS = 300  # per recording: a report overlays many recordings
REPORT_ANGLE_FRAMES = 400  # per recording, for the distributions


def active_reference(session: Session) -> ReferenceSet | None:
    return session.scalar(select(ReferenceSet).where(ReferenceSet.status == RefStatus.active.value))


def latest_score(rec: Recording) -> Score | None:
    """The score against the active reference if there is one, else the newest."""
    if not rec.scores:
        return None
    active = [s for s in rec.scores if s.reference_set.status == RefStatus.active.value]
    return active[0] if active else max(rec.scores, key=lambda s: s.id)


def umap_figure(
    reference: ReferenceSet | None,
    points: list[figures.Points],
    per_trace: int = figures.MAX_POINTS,
) -> dict[str, Any] | None:
    """Frames (label, side, coords) over the healthy UMAP of ``reference``."""
    return figures.umap_overlay(
        cache.healthy_umap(reference),
        points,
        version=reference.version if reference else "?",
        per_trace=per_trace,
    )


def recording_context(
    session: Session, *, recording: Recording, settings: Settings
) -> dict[str, Any]:
    """The recording page: status, summary, score, calibration card and figures."""
    done = recording.status == Status.done.value
    folder = cache.stored(recording.artifact_dir)
    summary = cache.summary(folder) if done else None
    score = latest_score(recording)
    overlays = [Path(o).name for o in (summary or {}).get("overlays", [])][:6]
    umap_fig = None
    if score is not None and done:
        coords = cache.npz_array(cache.stored(score.umap_path), "umap")
        umap_fig = umap_figure(
            score.reference_set, [(f"recording #{recording.id}", recording.side or "", coords)]
        )
    table = cache.angle_table(folder) if summary else None
    angles_fig = figures.angle_series(table.times_s, table.values, table.valid) if table else None
    return {
        "rec": recording,
        "stale": is_stale(recording),
        "visit": recording.visit,
        "patient": recording.visit.patient if recording.visit else None,
        "subject": recording.healthy_subject,
        "summary": summary,
        "score": score,
        "scores": recording.scores,
        "overlays": overlays,
        "angles_fig": angles_fig,
        "umap_fig": umap_fig,
        "synthetic": recording.synthetic or bool((summary or {}).get("synthetic")),
        "cal": calibration_view(recording=recording, settings=settings),
    }


def _patient_visits(session: Session, patient: Patient) -> list[Visit]:
    q = (
        select(Visit)
        .where(Visit.patient_id == patient.id)
        .order_by(Visit.date)
        .options(
            selectinload(Visit.recordings)
            .selectinload(Recording.scores)
            .selectinload(Score.reference_set)
        )
    )
    return list(session.scalars(q))


def _valid_angles(rec: Recording) -> np.ndarray | None:
    """A thinned sample (n, 18) of an analysed recording's valid frames, for distributions."""
    if rec.status != Status.done.value:
        return None
    table = cache.angle_table(cache.stored(rec.artifact_dir))
    if table is None:
        return None
    valid = table.values[table.valid]
    return valid[figures.thin(len(valid), REPORT_ANGLE_FRAMES)]


def patient_report(session: Session, *, patient: Patient) -> dict[str, Any]:
    """Scores and block counts per side over visits, UMAP overlay, angle distributions."""
    visits = _patient_visits(session, patient)
    ref = active_reference(session)
    scores: dict[str, tuple[list[str], list[float]]] = {}
    blocks: dict[str, tuple[list[str], list[int]]] = {}
    umap_points: list[figures.Points] = []
    dist: dict[str, list[np.ndarray]] = {}
    versions: set[str] = set()
    table = []
    for v in visits:
        day = v.date.isoformat()
        for rec in v.recordings:
            side = rec.side or rec.hand
            score = latest_score(rec)
            # both figures list every side, even one with no points in that figure
            s_dates, s_values = scores.setdefault(side, ([], []))
            b_dates, b_values = blocks.setdefault(side, ([], []))
            if score is not None and score.ratio is not None:
                s_dates.append(day)
                s_values.append(round(score.ratio, 3))
                versions.add(score.reference_version)
            if rec.block_count is not None:
                b_dates.append(day)
                b_values.append(rec.block_count)
            if score is not None and score.umap_path:
                coords = cache.npz_array(cache.stored(score.umap_path), "umap")
                umap_points.append((f"{day} {side}", side, coords))
            valid = _valid_angles(rec)
            if valid is not None:
                dist.setdefault(side, []).append(valid)
            table.append({"visit": v, "rec": rec, "score": score})
    span = [visits[0].date.isoformat(), visits[-1].date.isoformat()] if visits else []
    return {
        "visits": visits,
        "table": table,
        "reference": ref,
        "versions": sorted(versions),
        "score_fig": figures.scores_over_visits(scores, span),
        "block_fig": figures.blocks_over_visits(blocks),
        "umap_fig": umap_figure(ref, umap_points, per_trace=REPORT_UMAP_POINTS),
        "dist_fig": figures.angle_distributions(dist, cache.healthy_angles(ref)),
    }


def reference_context(session: Session, *, reference: ReferenceSet) -> dict[str, Any]:
    """A reference's page: its members, explained variance, healthy scores, healthy UMAP."""
    ctx: dict[str, Any] = {"ref": reference, "members": reference.members}
    ev = (reference.explained_variance or {}).get("ratio") or []
    ctx["ev_fig"] = figures.explained_variance(ev)
    ctx["scores_fig"] = ctx["umap_fig"] = None
    if reference.artifact_path:
        hs = cache.healthy_scores(reference)
        ctx["scores_fig"] = figures.healthy_scores(hs) if hs is not None else None
        ctx["umap_fig"] = umap_figure(reference, [])
    return ctx
