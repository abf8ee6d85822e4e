"""The patient report across visits, and the side-by-side comparison of two visits.

Gathers rows and cached artifact files; the meaning of a score comes from
``app.score_meaning``, figures from ``app.report_figures`` and ``app.figures``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload

from app import figures, norms, report_figures, score_meaning, storage
from app.angle_labels import ARM, FINGERS, LABELS, meaning
from app.config import get_settings
from app.models import Patient, Recording, ReferenceSet, Score, Status, Visit
from app.score_meaning import HealthyRange
from app.services import artifact_cache as cache
from app.services import healthy_sample, report_format, report_movement
from app.services.results import active_reference, healthy_range, umap_figure
from worker.pipeline.artifacts import ANGLES_CSV, calibration_applied
from worker.pipeline.kinematics import ANGLE_NAMES

TRUNK = ANGLE_NAMES.index("trunk")

REPORT_UMAP_POINTS = 300  # per recording: a report overlays many recordings


@dataclass
class RecRow:
    """One recording of the report, with what the page says about it."""

    visit: Visit
    rec: Recording
    colour_index: int  # the visit's colour: report_figures.visit_colour(colour_index)
    score: Score | None = None
    ratio: float | None = None
    delta: float | None = None  # change from this side's previous scored visit
    verdict: str = ""  # "change" | "within noise" | ""
    norms: str = ""
    quantiles: np.ndarray | None = None  # (5, 18) report_figures.percentiles, degrees
    folder: Path | None = None  # the analysis folder (absolute), None without one

    @property
    def medians(self) -> np.ndarray | None:
        """(18,) median angles of the valid frames, degrees."""
        return None if self.quantiles is None else self.quantiles[2]

    noise: dict[str, float] = field(default_factory=dict)  # angle -> degrees (summary.json)
    trunk_unknown: bool = False  # uncalibrated: the trunk angle is left out (``_load_angles``)

    @property
    def side(self) -> str:
        return self.rec.side or self.rec.hand

    @property
    def colour(self) -> str:
        return report_figures.visit_colour(self.colour_index)

    @property
    def label(self) -> str:
        return f"{self.visit.date.isoformat()} {self.side}"


def _visits(session: Session, patient: Patient) -> list[Visit]:
    q = (
        select(Visit)
        .where(Visit.patient_id == patient.id)
        .order_by(Visit.date, Visit.id)
        .options(selectinload(Visit.recordings).selectinload(Recording.scores))
    )
    return list(session.scalars(q))


def _under(root: Path, rel: str | None) -> Path | None:
    """A stored path made absolute against ``root`` (the media root, resolved once per page
    rather than once per file: resolving it costs a few system calls each time)."""
    if not rel:
        return None
    p = Path(rel)
    return p if p.is_absolute() else root / p


def _score_for(rec: Recording, active_id: int | None) -> Score | None:
    """The score against the active reference if there is one, else the newest (as
    ``results.latest_score``, without loading every score's reference row)."""
    if not rec.scores:
        return None
    active = [s for s in rec.scores if s.reference_set_id == active_id]
    return active[0] if active else max(rec.scores, key=lambda s: s.id)


@lru_cache(maxsize=1024)
def _quantiles(folder: str, _mtime: float) -> np.ndarray | None:
    table = cache.angle_table(Path(folder))
    return None if table is None else report_figures.percentiles(table.values[table.valid])


def _mtime(p: Path) -> float:
    try:
        return p.stat().st_mtime
    except OSError:
        return -1.0


def recording_quantiles(folder: Path | None) -> np.ndarray | None:
    """(5, 18) percentiles of an analysis's valid frames (once per angles.csv version)."""
    if folder is None:
        return None
    return _quantiles(str(folder), _mtime(folder / ANGLES_CSV))


def healthy_quantiles(ref: ReferenceSet | None) -> np.ndarray | None:
    """(5, 18) percentiles of the reference's healthy angles, or None (``healthy_sample``)."""
    boxes = healthy_sample.healthy_boxes(ref)
    return None if boxes is None else boxes.quantiles


def _load_angles(row: RecRow) -> None:
    if row.rec.status != Status.done.value:
        return
    row.quantiles = recording_quantiles(row.folder)
    summary = cache.summary(row.folder) or {}
    if row.quantiles is not None and not calibration_applied(summary):
        # Uncalibrated: the trunk angle is measured from the camera's axes, not gravity's
        # vertical, so it is no "trunk flexion from vertical": shown as not known.
        row.quantiles = row.quantiles.copy()  # the cached array is shared
        row.quantiles[:, TRUNK] = np.nan
        row.trunk_unknown = True
    noise = (summary.get("filtering") or {}).get("noise_deg") or {}
    row.noise = {k: float(v) for k, v in noise.items() if isinstance(v, int | float)}


def _rows(
    visits: list[Visit], patient: Patient, mdc: float | None, active_id: int | None
) -> list[RecRow]:
    rows: list[RecRow] = []
    previous: dict[str, float] = {}
    root = storage.media_root()
    table = norms.loaded_table(get_settings().var_dir)
    for k, v in enumerate(visits):
        for rec in v.recordings:
            row = RecRow(v, rec, k % len(report_figures.VISIT_COLOURS))
            row.folder = _under(root, rec.artifact_dir)
            row.score = _score_for(rec, active_id)
            if row.score is not None and row.score.ratio is not None:
                row.ratio = round(row.score.ratio, 3)
                if row.side in previous:
                    row.delta = round(row.ratio - previous[row.side], 3)
                    row.verdict = score_meaning.change_verdict(row.delta, mdc)
                previous[row.side] = row.ratio
            if rec.block_count is not None:
                row.norms = norms.norms_line(
                    sex=patient.sex,
                    birth_year=patient.birth_year,
                    day=v.date,
                    hand=rec.hand,
                    blocks=rec.block_count,
                    table=table,
                )
            _load_angles(row)
            rows.append(row)
    return rows


def angle_table(rows: list[RecRow]) -> list[dict[str, Any]]:
    """Per angle (all 18): words, what it measures and each row's median (degrees or None)."""
    shown = [r for r in rows if r.medians is not None]
    out = []
    for i, name in enumerate(ANGLE_NAMES):
        medians = [r.medians[i] for r in shown if r.medians is not None]
        out.append(
            {
                "name": name,
                "label": LABELS[name],
                "meaning": meaning(name),
                "medians": [None if not np.isfinite(m) else round(float(m), 1) for m in medians],
            }
        )
    return out


def _distribution_figs(rows: list[RecRow], healthy: np.ndarray | None) -> dict[str, Any]:
    groups = [(r.label, r.colour, r.quantiles) for r in rows if r.quantiles is not None]
    return {
        "arm_fig": report_figures.angle_boxes(groups, healthy, ARM, "Arm and trunk angles"),
        "finger_fig": report_figures.angle_boxes(groups, healthy, FINGERS, "Finger angles"),
    }


def _umap(ref: ReferenceSet | None, rows: list[RecRow]) -> dict[str, Any] | None:
    points: list[figures.Points] = []
    colours: list[str | None] = []
    root = storage.media_root()
    for r in rows:
        if r.score is not None and r.score.umap_path:
            coords = cache.npz_array(_under(root, r.score.umap_path), "umap")
            points.append((r.label, r.side, coords))
            colours.append(r.colour)
    if not points:
        return None
    return umap_figure(ref, points, per_trace=REPORT_UMAP_POINTS, colours=colours)


def _series(rows: list[RecRow], attr: str) -> dict[str, list[tuple[str, float]]]:
    out: dict[str, list[tuple[str, float]]] = {}
    for r in rows:
        value = r.ratio if attr == "ratio" else r.rec.block_count
        if value is not None:
            out.setdefault(r.side, []).append((r.visit.date.isoformat(), value))
    return out


def patient_report(
    session: Session,
    *,
    patient: Patient,
    a: int | None = None,
    b: int | None = None,
    figures: bool = True,
) -> dict[str, Any]:
    """The report: score meaning, series, per-visit angles, UMAP, norms, a two-visit table.

    ``figures=False`` leaves the score, block, angle and UMAP figures out (None), for callers
    that draw their own or none (the comparison page, the CSV export).
    """
    visits = _visits(session, patient)
    ref = active_reference(session)
    band = healthy_range(ref)
    active_id = ref.id if ref is not None else None
    rows = _rows(visits, patient, band.mdc if band else None, active_id)
    versions = sorted({r.score.reference_version for r in rows if r.ratio is not None and r.score})
    latest = next((r for r in reversed(rows) if r.ratio is not None), None)
    ctx: dict[str, Any] = {
        "m": report_format,  # the templates' number formatting
        "visits": visits,
        "rows": rows,
        "reference": ref,
        "versions": versions,
        "band": band,
        "latest": latest,
        "sentence": score_meaning.sentence(latest.ratio, band) if latest and latest.ratio else "",
        "below_median": score_meaning.below_median_words(band) if band else "",
        "d_words": score_meaning.D_WORDS,
        "b_words": score_meaning.B_WORDS,
        "series": {
            side: [r for r in rows if r.side == side and r.ratio is not None]
            for side in sorted({r.side for r in rows if r.ratio is not None})
        },
        "score_fig": report_figures.score_series(_series(rows, "ratio"), band) if figures else None,
        "block_fig": report_figures.block_series(_series(rows, "blocks")) if figures else None,
        "umap_fig": _umap(ref, rows) if figures else None,
        "angles": angle_table(rows),
        "angle_columns": [r for r in rows if r.medians is not None],
        "norms_lines": sorted({r.norms for r in rows if r.norms}),
        "citations": norms.CITATIONS,
        "has_age_sex": bool(patient.birth_year and patient.sex),
        "healthy_boxes": healthy_sample.healthy_boxes(ref),
        **(_distribution_figs(rows, healthy_quantiles(ref)) if figures else {}),
    }
    ctx.update(report_movement.movement_context(session, rows, ref))
    movement = {m.row.rec.id: m for m in ctx["movement_rows"]}
    ctx["compare"] = compare(rows, visits, band, a, b, movement=movement)
    return ctx


def _pick(visits: list[Visit], a: int | None, b: int | None) -> tuple[Visit, Visit] | None:
    by_id = {v.id: v for v in visits}
    if len(visits) < 2:
        return None
    va = by_id.get(a) if a is not None else None
    vb = by_id.get(b) if b is not None else None
    va = va or visits[0]
    vb = vb or (visits[-1] if visits[-1] is not va else visits[0])
    return (va, vb) if va.date <= vb.date else (vb, va)


def _diff(x: float | None, y: float | None) -> float | None:
    return None if x is None or y is None else round(y - x, 3)


def compare(
    rows: list[RecRow],
    visits: list[Visit],
    band: HealthyRange | None,
    a: int | None,
    b: int | None,
    movement: dict[int, report_movement.MovementRow] | None = None,
) -> dict[str, Any] | None:
    """Two visits side by side, per side: score, blocks, FMA-UE and angle medians with the
    difference, marked "within noise" where smaller than the threshold (score: MDC95;
    angles: the larger of the two recordings' per-angle noise, when the analyses give it),
    and the movement measures (``movement``: recording id -> its movement row)."""
    movement = movement or {}
    pair = _pick(visits, a, b)
    if pair is None:
        return None
    va, vb = pair
    mdc = band.mdc if band else None
    sides = []
    for side in sorted({r.side for r in rows if r.visit in pair}):
        ra = next((r for r in rows if r.visit is va and r.side == side), None)
        rb = next((r for r in rows if r.visit is vb and r.side == side), None)
        s_a, s_b = (ra.ratio if ra else None), (rb.ratio if rb else None)
        d_score = _diff(s_a, s_b)
        verdict = score_meaning.change_verdict(d_score, mdc) if d_score is not None else ""
        blk_a = ra.rec.block_count if ra else None
        blk_b = rb.rec.block_count if rb else None
        angles = []
        for i, name in enumerate(ANGLE_NAMES):
            m_a = float(ra.medians[i]) if ra and ra.medians is not None else None
            m_b = float(rb.medians[i]) if rb and rb.medians is not None else None
            m_a = m_a if m_a is not None and np.isfinite(m_a) else None
            m_b = m_b if m_b is not None and np.isfinite(m_b) else None
            noises = [r.noise[name] for r in (ra, rb) if r and name in r.noise]
            noise = max(noises) if noises else None
            d = _diff(m_a, m_b)
            within = d is not None and noise is not None and abs(d) < noise
            angles.append(
                {
                    "label": LABELS[name],
                    "a": m_a,
                    "b": m_b,
                    "diff": d,
                    "noise": noise,
                    "within": within,
                }
            )
        sides.append(
            {
                "side": side,
                "a": ra,
                "b": rb,
                "score_a": s_a,
                "score_b": s_b,
                "score_diff": d_score,
                "score_verdict": verdict,
                "blocks_a": blk_a,
                "blocks_b": blk_b,
                "blocks_diff": None if blk_a is None or blk_b is None else blk_b - blk_a,
                "angles": angles,
                "movement": report_movement.compare_rows(
                    movement.get(ra.rec.id) if ra else None,
                    movement.get(rb.rec.id) if rb else None,
                ),
            }
        )
    return {"a": va, "b": vb, "sides": sides, "mdc": mdc}


def compare_context(
    session: Session, *, patient: Patient, a: int | None, b: int | None
) -> dict[str, Any]:
    """The comparison page: the report's comparison plus distributions and UMAP of the two."""
    ctx = patient_report(session, patient=patient, a=a, b=b, figures=False)
    cmp = ctx["compare"]
    if cmp is not None:
        pair_rows = [r for r in ctx["rows"] if r.visit in (cmp["a"], cmp["b"])]
        ctx.update(_distribution_figs(pair_rows, healthy_quantiles(ctx["reference"])))
        ctx["umap_fig"] = _umap(ctx["reference"], pair_rows)
    return ctx


def report_rows_for_csv(rows: list[RecRow]) -> list[dict[str, Any]]:
    """The per-visit table's rows for ``exports.report_csv``, with each recording's movement
    measures (``report_movement.measures``)."""
    return [
        {
            **report_movement.measures(report_movement.movement_row(r)),
            "visit_date": r.visit.date.isoformat(),
            "fma_ue": r.visit.fma_ue,
            "recording_id": r.rec.id,
            "hand": r.rec.hand,
            "side": r.rec.side,
            "blocks": r.rec.block_count,
            "status": r.rec.status,
            "score": r.ratio,
            "score_change": r.delta,
            "change_vs_noise": r.verdict,
            "reference": r.score.reference_version if r.score else None,
        }
        for r in rows
    ]
