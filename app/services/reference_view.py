"""What the admin's reference pages show: a version's members (by subject code, each with its
own healthy score), what B and the parameters mean, how stable the reference is, and how far
the re-score against it is; the build form's candidates and advice."""

from __future__ import annotations

from dataclasses import asdict, fields
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app import figures
from app.models import HealthySubject, Recording, ReferenceSet
from app.services import artifact_cache as cache
from app.services import reference_quality as quality
from app.services import references, scores
from app.services.reference_cache import load_reference
from worker.pipeline.errors import InvalidReferenceError
from worker.pipeline.reference import Reference, ReferenceParams

# each build parameter in words (worker.pipeline.reference.ReferenceParams)
PARAM_WORDS = {
    "k": "nearest healthy frames each frame is compared with",
    "n_components": "principal components kept of the 14 finger angles",
    "umap_neighbors": "UMAP neighbours (map layout only, not the score)",
    "umap_min_dist": "UMAP minimum distance (map layout only)",
    "seed": "random seed of the map (same seed, same map)",
    "min_valid_frames": "fewest tracked frames a recording needs to be used or scored",
    "umap_max_frames": "most healthy frames the map is fitted on (0 = all)",
}
B_WORDS = (
    "B is the typical distance, in degrees, from one healthy frame to its nearest healthy "
    "frames of other people (finger-posture components plus shoulder, elbow, wrist and trunk "
    "angles). A recording's distance D divided by B is its score: healthy movement scores "
    "about 1, larger is further from healthy."
)


def model_of(ref: ReferenceSet) -> Reference | None:
    """The built reference file, or None (not built, missing or damaged)."""
    if not ref.artifact_path:
        return None
    try:
        return load_reference(ref.artifact_path)
    except (OSError, ValueError, InvalidReferenceError):
        return None


def parameters(ref: ReferenceSet, model: Reference | None) -> list[dict[str, Any]]:
    """Every build parameter with its value, its meaning and whether it is the default."""
    default = asdict(ReferenceParams())
    if model is not None:
        used = asdict(model.params)
    else:
        known = {f.name for f in fields(ReferenceParams)}
        used = {**default, **{k: v for k, v in (ref.params or {}).items() if k in known}}
    return [
        {"name": k, "value": v, "words": PARAM_WORDS.get(k, k), "default": v == default.get(k)}
        for k, v in used.items()
    ]


def stability(model: Reference) -> dict[str, Any]:
    """How much the reference depends on who is in it.

    ``b_low``/``b_high``: B recomputed (approximately: the frames' neighbours are kept) with
    each subject left out in turn; ``change_pct``: the largest change of any score that
    follows (scores are D / B). ``healthy_*``: the members' own leave-subject-out scores.
    """
    dist = np.asarray(model.healthy_frame_distance, dtype=float)
    subj = np.asarray(model.healthy_subject)
    without = [float(dist[subj != s].mean()) for s in np.unique(subj) if (subj != s).any()]
    b = float(model.B)
    hs = np.asarray(model.healthy_scores, dtype=float)
    lo, hi = (min(without), max(without)) if without else (b, b)
    change = max(abs(b / lo - 1), abs(b / hi - 1)) if lo > 0 and hi > 0 else float("nan")
    return {
        "subjects": int(np.unique(subj).size),
        "b": b,
        "b_low": lo,
        "b_high": hi,
        "change_pct": 100 * change,
        "healthy_min": float(hs.min()) if hs.size else None,
        "healthy_median": float(np.median(hs)) if hs.size else None,
        "healthy_max": float(hs.max()) if hs.size else None,
    }


def _axes(fig: dict[str, Any] | None, x: str, y: str) -> dict[str, Any] | None:
    """Name a figure's axes (kept where the figure already names them)."""
    if fig is None:
        return None
    layout = fig.setdefault("layout", {})
    for axis, text in (("xaxis", x), ("yaxis", y)):
        ax = layout.setdefault(axis, {})
        ax.setdefault("title", {"text": text})
    return fig


def members(session: Session, ref: ReferenceSet, model: Reference | None) -> list[dict[str, Any]]:
    """The members by subject code, with each one's leave-subject-out score and frames."""
    scored = model.member_scores() if model else []
    if not ref.members:  # imported: the members are the other clinic's, named in the file
        return [
            {"subject": s["subject_id"], "recording_id": s["recording_id"], "exists": False,
             "score": s["score"], "frames": s["frames"], "used": True}
            for s in scored
        ]  # fmt: skip
    codes = {i: c for i, c in session.execute(select(HealthySubject.id, HealthySubject.code))}
    per_rec = {s["recording_id"]: s for s in scored}
    out = []
    for m in sorted(ref.members, key=lambda m: (codes.get(m.healthy_subject_id, ""), m.id)):
        own = per_rec.get(str(m.recording_id))
        out.append(
            {
                "subject": codes.get(m.healthy_subject_id, f"H{m.healthy_subject_id}"),
                "recording_id": m.recording_id,
                "exists": session.get(Recording, m.recording_id) is not None,
                "score": own["score"] if own else None,
                "frames": own["frames"] if own else None,
                "used": own is not None or model is None,
            }
        )
    return out


def reference_page(session: Session, *, reference: ReferenceSet) -> dict[str, Any]:
    """A reference version's page."""
    model = model_of(reference)
    ev = (reference.explained_variance or {}).get("ratio") or []
    hs = cache.healthy_scores(reference) if reference.artifact_path else None
    umap = None
    if reference.artifact_path:
        umap = figures.umap_overlay(cache.healthy_umap(reference), [], version=reference.version)
    active = scores.active_reference(session)
    return {
        "ref": reference,
        "members": members(session, reference, model),
        "excluded": [
            {"recording_id": r, "reason": w} for r, w in (model.excluded if model else ())
        ],
        "params": parameters(reference, model),
        "b_words": B_WORDS,
        "stability": stability(model) if model is not None else None,
        "advice": quality.subject_advice(reference.n_subjects or 0),
        "progress": scores.rescore_progress(session, reference=reference)
        if reference.artifact_path
        else None,
        "is_active": active is not None and active.id == reference.id,
        "active_version": active.version if active is not None else None,
        "refusal": references.synthetic_refusal(session, reference=reference),
        "ev_fig": _axes(
            figures.explained_variance(ev),
            "finger-angle principal component",
            "fraction of finger-angle variance",
        ),
        "scores_fig": _axes(
            figures.healthy_scores(hs) if hs is not None else None,
            "leave-subject-out score (D / B; healthy ≈ 1)",
            "healthy recordings",
        ),
        "umap_fig": _axes(umap, "UMAP 1 (unitless)", "UMAP 2 (unitless)"),
    }


def build_page(session: Session) -> dict[str, Any]:
    """The reference list and the build form: every candidate with its quality, and what the
    default selection's number of subjects means."""
    found = quality.candidates(session)
    ticked_subjects = {c.subject for c in found if c.ticked}
    active = scores.active_reference(session)
    model = model_of(active) if active is not None else None
    return {
        "active": active,
        "active_stability": stability(model) if model is not None else None,
        "references": references.list_references(session),
        "candidates": found,
        "all_subjects": len({c.subject for c in found}),
        "ticked_subjects": len(ticked_subjects),
        "advice": quality.subject_advice(len(ticked_subjects)),
        "min_subjects": quality.MIN_SUBJECTS,
        "paper_subjects": quality.PAPER_SUBJECTS,
    }
