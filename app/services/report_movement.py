"""The report's movement section (issue 13): cycle time, smoothness, the video's block count
beside the therapist's, and per-phase deviation scores over visits, with healthy ranges.

Reads each recording's movement.json through ``app.services.movement.read_cached`` (once per
change) and its score's stored per-phase scores (``Score.phases``); the healthy ranges come
from the reference: per-phase score bands from the reference file (``Reference.summary``), the
cycle-time and smoothness ranges from its member recordings' own movement.json.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app import report_figures
from app.models import Recording, ReferenceMember, ReferenceSet, Status
from app.report_figures import Band
from app.services import artifact_cache as cache
from app.services.movement import FULL_TEST_S, read_cached
from app.services.reference_cache import load_reference
from worker.pipeline.errors import InvalidReferenceError
from worker.pipeline.movement import PHASES

if TYPE_CHECKING:
    from app.services.report import RecRow


@dataclass
class MovementRow:
    """One analysed recording's movement measures, for the report's movement table."""

    row: RecRow
    transports: int | None = None  # completed transports the video counted
    cycle_s: float | None = None  # median duration of the completed cycles, seconds
    sparc: float | None = None  # median SPARC of the completed cycles (closer to 0: smoother)
    reason: str = ""  # why no cycle was found ("" when some were)
    phases: dict[str, float | None] = field(default_factory=dict)  # phase -> D_p / B_p
    phases_reason: str = ""  # why there are no per-phase scores

    @property
    def count_diff(self) -> int | None:
        """Video transports minus the therapist's count, or None without both (or when the
        recording is shorter than the test, so the counts are not comparable)."""
        blocks = self.row.rec.block_count
        seconds = float((self.row.rec.media or {}).get("duration_s") or 0.0)
        if self.transports is None or blocks is None or seconds < FULL_TEST_S:
            return None
        return self.transports - blocks


def _num(x: Any) -> float | None:
    return float(x) if isinstance(x, int | float) else None


def movement_row(row: RecRow) -> MovementRow | None:
    """The movement measures of one report row; None when it has neither a movement.json
    nor per-phase scores (not analysed, or analysed before movement analysis existed)."""
    data = None
    if row.rec.status == Status.done.value:
        data = read_cached(cache.stored(row.rec.artifact_dir))
    out = MovementRow(row)
    if data is not None:
        median = data.get("median") or {}
        out.transports = int(data.get("transports") or 0)
        out.cycle_s = _num(median.get("duration_s"))
        out.sparc = _num(median.get("sparc"))
        out.reason = str(data.get("reason") or "")
    stored = row.score.phases if row.score is not None else None
    if stored:
        out.phases = {p: _num((stored.get("phases") or {}).get(p, {}).get("score")) for p in PHASES}
        out.phases_reason = str(stored.get("reason") or "")
    elif row.score is not None:
        out.phases_reason = "scored before per-phase scores existed"
    if data is None and not any(v is not None for v in out.phases.values()):
        return None
    return out


@lru_cache(maxsize=4)
def _phase_bands(path: str, _mtime: float) -> dict[str, Band]:
    try:
        phases = load_reference(path).summary().get("phases") or {}
    except (OSError, ValueError, InvalidReferenceError):
        return {}
    out: dict[str, Band] = {}
    for p in PHASES:
        h = (phases.get(p) or {}).get("healthy_scores")
        if h:
            out[p] = (float(h["min"]), float(h["median"]), float(h["max"]))
    return out


def phase_bands(ref: ReferenceSet | None) -> dict[str, Band]:
    """Per phase, the healthy members' per-phase scores (lowest, median, highest) of a built
    reference; {} without one or for a reference built before phases existed."""
    p = cache.stored(ref.artifact_path) if ref is not None else None
    if p is None:
        return {}
    try:
        mtime = p.stat().st_mtime
    except OSError:
        return {}
    return _phase_bands(str(p), mtime)


def _band(values: Sequence[float]) -> Band | None:
    if not values:
        return None
    v = sorted(values)
    mid = len(v) // 2
    median = v[mid] if len(v) % 2 else 0.5 * (v[mid - 1] + v[mid])
    return (round(v[0], 3), round(median, 3), round(v[-1], 3))


def healthy_movement(session: Session, ref: ReferenceSet | None) -> dict[str, Band | None]:
    """The range of the reference members' median cycle time (s) and SPARC, from their own
    movement.json files (members analysed before movement analysis existed are left out)."""
    if ref is None:
        return {"cycle_s": None, "sparc": None}
    q = (
        select(Recording.artifact_dir)
        .join(ReferenceMember, ReferenceMember.recording_id == Recording.id)
        .where(ReferenceMember.reference_set_id == ref.id, Recording.artifact_dir.is_not(None))
    )
    cycle, sparc = [], []
    for folder in session.scalars(q):
        median = (read_cached(cache.stored(folder)) or {}).get("median") or {}
        if (c := _num(median.get("duration_s"))) is not None:
            cycle.append(c)
        if (s := _num(median.get("sparc"))) is not None:
            sparc.append(s)
    return {"cycle_s": _band(cycle), "sparc": _band(sparc)}


def _by_side(rows: list[MovementRow], attr: str) -> dict[str, list[tuple[str, float]]]:
    out: dict[str, list[tuple[str, float]]] = {}
    for m in rows:
        value = getattr(m, attr)
        if value is not None:
            out.setdefault(m.row.side, []).append((m.row.visit.date.isoformat(), value))
    return out


def _by_phase(rows: list[MovementRow]) -> dict[str, dict[str, list[tuple[str, float]]]]:
    out: dict[str, dict[str, list[tuple[str, float]]]] = {}
    for p in PHASES:
        for m in rows:
            value = m.phases.get(p)
            if value is not None:
                side = out.setdefault(p, {}).setdefault(m.row.side, [])
                side.append((m.row.visit.date.isoformat(), round(value, 3)))
    return out


def movement_context(
    session: Session, rows: list[RecRow], ref: ReferenceSet | None
) -> dict[str, Any]:
    """The report's movement section: its table rows, figures and healthy ranges."""
    mrows = [m for r in rows if (m := movement_row(r)) is not None]
    healthy = healthy_movement(session, ref) if mrows else {"cycle_s": None, "sparc": None}
    bands = phase_bands(ref) if mrows else {}
    return {
        "movement_rows": mrows,
        "movement_phases": PHASES,
        "phase_bands": bands,
        "healthy_movement": healthy,
        "cycle_fig": report_figures.measure_series(
            _by_side(mrows, "cycle_s"),
            title="Median transfer cycle time per side over visits",
            y_title="seconds per cycle",
            unit="Median cycle time (s)",
            band=healthy["cycle_s"],
        ),
        "sparc_fig": report_figures.measure_series(
            _by_side(mrows, "sparc"),
            title="Movement smoothness (median SPARC) per side over visits",
            y_title="SPARC (closer to 0 = smoother)",
            unit="Median SPARC",
            band=healthy["sparc"],
        ),
        "phase_fig": report_figures.phase_series(_by_phase(mrows), bands),
    }
