"""What the recording page, the patient report and a reference's page show.

Each view takes the caller's session, gathers rows and cached artifact files
(``artifact_cache``) and hands arrays to the pure figure builders (``app.figures``).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app import figures, score_meaning
from app.config import Settings
from app.models import Recording, ReferenceSet, RefStatus, Score, Status
from app.score_meaning import HealthyRange
from app.services import artifact_cache as cache
from app.services.calibration_view import calibration_view
from app.services.movement import movement_view
from app.services.people import people_view
from app.services.progress import is_stale
from app.services.reference_cache import load_reference
from app.services.scores import rescoring_against
from worker.pipeline.artifacts import SUMMARY_JSON, calibration_applied
from worker.pipeline.errors import InvalidReferenceError

OVERLAYS_SHOWN = 6  # overlay previews on the page, spread over the recording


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
    colours: list[str | None] | None = None,
) -> dict[str, Any] | None:
    """Frames (label, side, coords) over the healthy UMAP of ``reference``."""
    return figures.umap_overlay(
        cache.healthy_umap(reference),
        points,
        version=reference.version if reference else "?",
        per_trace=per_trace,
        colours=colours,
    )


def spread(items: list[str], n: int) -> list[str]:
    """At most ``n`` of ``items``, evenly spaced from first to last (previews over the whole
    recording, not its first seconds)."""
    if len(items) <= n:
        return items
    return [items[round(i * (len(items) - 1) / (n - 1))] for i in range(n)]


@lru_cache(maxsize=8)
def _range_of(path: str, _mtime: float) -> HealthyRange | None:
    try:
        model = load_reference(path)
    except (OSError, ValueError, InvalidReferenceError):
        return None
    scores = np.asarray(model.healthy_scores, dtype=float).ravel()
    subjects = [m.subject_id for m in model.members]
    if len(subjects) != len(scores):  # an older file: every recording its own subject
        subjects = [str(i) for i in range(len(scores))]
    return score_meaning.healthy_range(scores, subjects)


def healthy_range(ref: ReferenceSet | None) -> HealthyRange | None:
    """The healthy band and noise threshold of a built reference, or None."""
    p = cache.stored(ref.artifact_path) if ref is not None else None
    if p is None:
        return None
    try:
        mtime = p.stat().st_mtime
    except OSError:
        return None
    return _range_of(str(p), mtime)


# pose.follow.PEOPLE_CHECK's words (not imported: it pulls the decoder into the web process)
PEOPLE_CHECK = "Check the choice on the recording page."


def _page_words(warning: str, healthy: bool) -> str:
    """A pipeline warning worded for the recording page: the people check points at the card
    below, and a healthy subject's recording does not say "patient"."""
    warning = warning.replace(PEOPLE_CHECK, "Check the choice under “People in view” below.")
    if healthy:
        warning = warning.replace("The patient's", "The subject's").replace(
            "patient's", "subject's"
        )
    return warning


def score_words(score: Score | None) -> dict[str, Any]:
    """The score card's plain words: the sentence, the healthy band, D and B defined."""
    band = healthy_range(score.reference_set) if score is not None else None
    ratio = score.ratio if score is not None else None
    return {
        "band": band,
        "score_sentence": score_meaning.sentence(ratio, band) if ratio is not None else "",
        "d_words": score_meaning.D_WORDS,
        "b_words": score_meaning.B_WORDS,
    }


def recording_context(
    session: Session, *, recording: Recording, settings: Settings
) -> dict[str, Any]:
    """The recording page: status, summary, score, calibration card and figures."""
    done = recording.status == Status.done.value
    folder = cache.stored(recording.artifact_dir)
    # A re-run (another person chosen, a retry) replaces the folder only once it is done, so
    # the earlier result stays readable meanwhile; the page says it is the previous one.
    rerun = recording.status not in (Status.done.value, Status.failed.value)
    previous = rerun and folder is not None and (folder / SUMMARY_JSON).is_file()
    summary = cache.summary(folder) if done or previous else None
    if summary:  # worded for this page (the CLI prints the same warnings)
        healthy = recording.healthy_subject_id is not None  # a healthy subject, no patient
        summary = {
            **summary,
            "warnings": [_page_words(w, healthy) for w in summary.get("warnings", [])],
        }
    score = latest_score(recording)
    overlays = spread([Path(o).name for o in (summary or {}).get("overlays", [])], OVERLAYS_SHOWN)
    umap_fig = None
    if score is not None and (done or previous):
        coords = cache.npz_array(cache.stored(score.umap_path), "umap")
        umap_fig = umap_figure(
            score.reference_set, [(f"recording #{recording.id}", recording.side or "", coords)]
        )
    table = cache.angle_table(folder) if summary else None
    angles_fig = (
        figures.angle_series(
            table.times_s, table.values, table.valid, calibration_applied(summary or {})
        )
        if table
        else None
    )
    return {
        "rec": recording,
        "previous_result": previous,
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
        **score_words(score),
        "synthetic": recording.synthetic or bool((summary or {}).get("synthetic")),
        "cal": calibration_view(recording=recording, settings=settings),
        "rescoring": rescoring_against(session, recording=recording),
        "movement": movement_view(folder, recording=recording, summary=summary),
        "people": people_view(recording, summary),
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
