"""The report's movement section (issue 13): cycle time, smoothness, the video's block count
beside the therapist's, and per-phase deviation scores over visits, with healthy ranges.

Reads each recording's movement.json through ``app.services.movement.read_cached`` (once per
change) and its score's stored per-phase scores (``Score.phases``); the healthy ranges come
from the reference: per-phase score bands from the reference file (``Reference.summary``), the
cycle-time and smoothness ranges from its member recordings' own movement.json. ``measures``
and ``compare_rows`` give the same measures (with per-phase median durations) to the two-visit
comparison and the per-visit CSV.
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
    phase_s: dict[str, float | None] = field(default_factory=dict)  # phase -> median s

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
        data = read_cached(row.folder)
    out = MovementRow(row)
    if data is not None:
        median = data.get("median") or {}
        out.transports = int(data.get("transports") or 0)
        out.cycle_s = _num(median.get("duration_s"))
        out.sparc = _num(median.get("sparc"))
        out.reason = str(data.get("reason") or "")
        out.phase_s = _durations_of(data)
    stored = row.score.phases if row.score is not None else None
    if stored:
        out.phases = {p: _num((stored.get("phases") or {}).get(p, {}).get("score")) for p in PHASES}
        out.phases_reason = str(stored.get("reason") or "")
    elif row.score is not None:
        out.phases_reason = "scored before per-phase scores existed"
    if data is None and not any(v is not None for v in out.phases.values()):
        return None
    return out


def phase_durations(cycles: Sequence[dict[str, Any]]) -> dict[str, float | None]:
    """Per phase, the median duration (s, 3 decimals) over the completed cycles of a
    movement.json's ``cycles`` (each with ``completed`` and ``phases_s``); None for a phase
    no completed cycle timed."""
    out: dict[str, float | None] = {}
    for p in PHASES:
        vals = [v for c in cycles if c.get("completed")
                if (v := _num((c.get("phases_s") or {}).get(p))) is not None]  # fmt: skip
        out[p] = _median(vals)
    return out


_DURATIONS: dict[int, tuple[dict[str, Any], dict[str, float | None]]] = {}


def _durations_of(data: dict[str, Any]) -> dict[str, float | None]:
    """``phase_durations`` of a movement.json as ``read_cached`` shares it: once per file
    version (keyed by the shared dict itself, kept alive here so its id stays its own)."""
    hit = _DURATIONS.get(id(data))
    if hit is not None and hit[0] is data:
        return hit[1]
    if len(_DURATIONS) >= 256:
        _DURATIONS.clear()
    out = phase_durations(data.get("cycles") or [])
    _DURATIONS[id(data)] = (data, out)
    return out


def _median(values: Sequence[float]) -> float | None:
    if not values:
        return None
    v = sorted(values)
    mid = len(v) // 2
    return round(v[mid] if len(v) % 2 else 0.5 * (v[mid - 1] + v[mid]), 3)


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
    median = _median(values)
    if median is None:
        return None
    return (round(min(values), 3), median, round(max(values), 3))


# (row id, version, created, file, file mtime) -> bands: the row's identity as well as the
# file's, so a database rebuilt with the same ids (tests, a restore) never reads another's
_HEALTHY: dict[tuple[Any, ...], dict[str, Band | None]] = {}


def healthy_movement(session: Session, ref: ReferenceSet | None) -> dict[str, Band | None]:
    """The range of the reference members' median cycle time (s) and SPARC, from their own
    movement.json files (members analysed before movement analysis existed are left out).

    Computed once per built reference file (its members never change once built), not on
    every report view."""
    if ref is None:
        return {"cycle_s": None, "sparc": None}
    p = cache.stored(ref.artifact_path)
    try:
        key = (ref.id, ref.version, ref.created_at, str(p), p.stat().st_mtime) if p else None
    except OSError:
        key = None
    if key is not None and key in _HEALTHY:
        return _HEALTHY[key]
    out = _member_movement(session, ref)
    if key is not None:
        if len(_HEALTHY) >= 8:
            _HEALTHY.clear()
        _HEALTHY[key] = out
    return out


def _member_movement(session: Session, ref: ReferenceSet) -> dict[str, Band | None]:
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


# (key, words, format) of the movement measures a comparison and the CSV carry
MEASURES: tuple[tuple[str, str, str], ...] = (
    ("transports", "Blocks the video counted", "%d"),
    ("cycle_s", "Median cycle time (s)", "%.2f"),
    ("sparc", "Smoothness, median SPARC (closer to 0 = smoother)", "%.2f"),
    *((f"score_{p}", f"Deviation score, {p} phase", "%.2f") for p in PHASES),
    *((f"{p}_s", f"Median {p} duration (s)", "%.2f") for p in PHASES),
)


def measures(m: MovementRow | None) -> dict[str, float | int | None]:
    """A recording's movement measures by ``MEASURES`` key (None where not measured): the CSV
    columns ``transports, cycle_s, sparc, score_<phase>…, <phase>_s…``."""
    out: dict[str, float | int | None] = dict.fromkeys(k for k, _, _ in MEASURES)
    if m is None:
        return out
    out.update(transports=m.transports, cycle_s=m.cycle_s, sparc=m.sparc)
    for p in PHASES:
        score = m.phases.get(p)
        out[f"score_{p}"] = None if score is None else round(score, 3)
        out[f"{p}_s"] = m.phase_s.get(p)
    return out


def compare_rows(a: MovementRow | None, b: MovementRow | None) -> list[dict[str, Any]]:
    """Two recordings' movement measures side by side (one side of a two-visit comparison):
    per measure its words, format, both values and b − a; [] when neither has any."""
    if a is None and b is None:
        return []
    ma, mb = measures(a), measures(b)
    rows = []
    for key, words, fmt in MEASURES:
        x, y = ma[key], mb[key]
        if x is None and y is None:
            continue
        diff = None if x is None or y is None else round(y - x, 3)
        rows.append({"key": key, "label": words, "fmt": fmt, "a": x, "b": y, "diff": diff})
    return rows
