"""The patient report's figures: scores and blocks over visits, per-visit angle distributions.

Pure functions like ``app.figures``: arrays and ISO dates in, Plotly dicts out, or None when
there is nothing to draw (the page then shows an empty state, never an empty chart with
invented axes). Each figure carries ``alt``: a short text alternative for screen readers.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from app.angle_labels import SHORT
from app.figures import SIDE_COLOURS, Figure, to_list
from app.score_meaning import HealthyRange
from worker.pipeline.kinematics import ANGLE_NAMES

# Distinct, colour-blind-friendly colours (Okabe–Ito), one per visit in date order.
VISIT_COLOURS = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#D55E00", "#56B4E9", "#000000")
HEALTHY_COLOUR = "#9a9a9a"
Series = Mapping[str, Sequence[tuple[str, float]]]  # side -> [(ISO date, value)]


def visit_colour(k: int) -> str:
    return VISIT_COLOURS[k % len(VISIT_COLOURS)]


def _date_range(dates: Sequence[str]) -> list[str]:
    """An x range padding the visits' dates by 10 % (at least 14 days) on each side: one
    visit then gets a readable date axis rather than ticks in milliseconds."""
    days = sorted(dt.date.fromisoformat(d) for d in dates)
    pad = max(dt.timedelta(days=14), (days[-1] - days[0]) / 10)
    return [(days[0] - pad).isoformat(), (days[-1] + pad).isoformat()]


def _date_axis(x_range: list[str]) -> dict[str, Any]:
    return {"type": "date", "range": x_range, "tickformat": "%d %b %Y", "title": {"text": "visit"}}


def _lines(by_side: Series) -> list[dict[str, Any]]:
    return [
        {
            "type": "scatter",
            "mode": "lines+markers",
            "name": side,
            "x": [d for d, _ in pts],
            "y": [v for _, v in pts],
            "line": {"color": SIDE_COLOURS.get(side)},
        }
        for side, pts in sorted(by_side.items())
        if pts
    ]


def _alt(by_side: Series, unit: str) -> str:
    parts = [
        f"{side}: " + " → ".join(f"{round(v, 2):g} ({d})" for d, v in pts)
        for side, pts in sorted(by_side.items())
        if pts
    ]
    return f"{unit} per visit. " + "; ".join(parts) + "."


def score_series(by_side: Series, band: HealthyRange | None) -> Figure | None:
    """Scores per side over visits, with the healthy band (5th–95th percentile) and median."""
    dates = [d for pts in by_side.values() for d, _ in pts]
    if not dates:
        return None
    x0, x1 = _date_range(dates)
    traces: list[dict[str, Any]] = []
    if band is not None:
        traces.append(
            {
                "type": "scatter",
                "mode": "lines",
                "name": f"healthy range {band.low:.2f}–{band.high:.2f}",
                "x": [x0, x1, x1, x0, x0],
                "y": [band.low, band.low, band.high, band.high, band.low],
                "fill": "toself",
                "fillcolor": "rgba(22,163,74,0.15)",
                "line": {"width": 0},
                "hoverinfo": "skip",
            }
        )
    median = band.median if band is not None else 1.0
    traces.append(
        {
            "type": "scatter",
            "mode": "lines",
            "name": f"healthy median {median:.2f}" if band else "healthy ≈ 1",
            "x": [x0, x1],
            "y": [median, median],
            "line": {"dash": "dot", "color": "#166534"},
        }
    )
    layout = {
        "title": {"text": "Deviation score per side over visits"},
        "height": 340,
        "margin": {"t": 40},
        "xaxis": _date_axis([x0, x1]),
        "yaxis": {"title": {"text": "score (D / B; healthy ≈ 1)"}, "rangemode": "tozero"},
    }
    alt = _alt(by_side, "Deviation score")
    if band is not None:
        alt += f" Healthy range {band.low:.2f}–{band.high:.2f}, median {band.median:.2f}."
    return {"data": [*_lines(by_side), *traces], "layout": layout, "alt": alt}


def block_series(by_side: Series) -> Figure | None:
    """Blocks moved in 60 s per side over visits."""
    dates = [d for pts in by_side.values() for d, _ in pts]
    if not dates:
        return None
    layout = {
        "title": {"text": "Blocks moved per side over visits"},
        "height": 340,
        "margin": {"t": 40},
        "xaxis": _date_axis(_date_range(dates)),
        "yaxis": {"title": {"text": "blocks in 60 s"}, "rangemode": "tozero"},
    }
    return {"data": _lines(by_side), "layout": layout, "alt": _alt(by_side, "Blocks moved")}


QUANTILES = (5, 25, 50, 75, 95)


def percentiles(values: np.ndarray) -> np.ndarray:
    """(5, k) 5th, 25th, 50th, 75th, 95th percentile per column of (n, k), NaNs left out;
    NaN for a column without values. Same as ``np.nanpercentile`` (linear interpolation),
    in one sort instead of a Python loop per column."""
    v = np.sort(np.asarray(values, dtype=np.float64), axis=0)  # NaN sorts last
    if v.ndim != 2:
        raise ValueError(f"values must be (n, k), got {v.shape}")
    count = (~np.isnan(v)).sum(axis=0)
    cols = np.arange(v.shape[1])
    out = np.full((len(QUANTILES), v.shape[1]), np.nan)
    if len(v) == 0:
        return out
    for j, q in enumerate(QUANTILES):
        pos = np.maximum(count - 1, 0) * (q / 100.0)
        lo = np.floor(pos).astype(np.int64)
        hi = np.minimum(lo + 1, np.maximum(count - 1, 0))
        frac = pos - lo
        out[j] = np.where(count > 0, v[lo, cols] * (1 - frac) + v[hi, cols] * frac, np.nan)
    return out


def angle_boxes(
    groups: Sequence[tuple[str, str | None, np.ndarray]],
    healthy: np.ndarray | None,
    names: Sequence[str],
    title: str,
) -> Figure | None:
    """Box plots of ``names`` angles, one box per group (e.g. per visit and side) and angle.

    Args:
        groups: (label, colour, (5, 18) ``percentiles`` of its frames, degrees in ANGLE_NAMES
            order) per group.
        healthy: (5, 18) percentiles of the healthy frames, drawn first in grey; None leaves
            it out (and the title then does not promise a healthy comparison).
        names: the angles to draw (ANGLE_NAMES entries), in words on the axis.

    Boxes span the 25th–75th percentile with the median; whiskers reach the 5th and 95th.
    """
    cols = [ANGLE_NAMES.index(n) for n in names]
    rows: list[tuple[str, str | None, np.ndarray]] = []
    if healthy is not None:
        rows.append(("healthy", HEALTHY_COLOUR, healthy))
    rows += list(groups)
    traces: list[dict[str, Any]] = []
    shown: list[str] = []
    for label, colour, quantiles in rows:
        q = np.asarray(quantiles)[:, cols]
        if not np.isfinite(q).any():
            continue
        traces.append(
            {
                "type": "box",
                "name": label,
                "x": [SHORT[n] for n in names],
                "q1": to_list(q[1]),
                "median": to_list(q[2]),
                "q3": to_list(q[3]),
                "lowerfence": to_list(q[0]),
                "upperfence": to_list(q[4]),
                "marker": {"color": colour},
            }
        )
        shown.append(label)
    if not any(name != "healthy" for name in shown):
        return None
    vs = " vs healthy" if shown[0] == "healthy" else ""
    layout = {
        "title": {"text": f"{title}{vs}: box 25–75 %, line median, whiskers 5–95 %"},
        "boxmode": "group",
        "height": 420,
        "yaxis": {"title": {"text": "degrees (0 = straight)"}},
        "margin": {"t": 40},
    }
    alt = (
        f"{title}: {len(names)} angles for {', '.join(shown)}; medians "
        "per visit are in the angle table below."
    )
    return {"data": traces, "layout": layout, "alt": alt}


# ---- movement over visits (issue 13) -----------------------------------------------------

Band = tuple[float, float, float]  # (lowest, median, highest) among healthy recordings


def _band_traces(band: Band, x_range: list[str], name: str) -> list[dict[str, Any]]:
    low, median, high = band
    x0, x1 = x_range
    return [
        {
            "type": "scatter",
            "mode": "lines",
            "name": f"{name} {low:.2f}–{high:.2f}",
            "x": [x0, x1, x1, x0, x0],
            "y": [low, low, high, high, low],
            "fill": "toself",
            "fillcolor": "rgba(22,163,74,0.15)",
            "line": {"width": 0},
            "hoverinfo": "skip",
        },
        {
            "type": "scatter",
            "mode": "lines",
            "name": f"healthy median {median:.2f}",
            "x": [x0, x1],
            "y": [median, median],
            "line": {"dash": "dot", "color": "#166534"},
        },
    ]


def measure_series(
    by_side: Series, *, title: str, y_title: str, unit: str, band: Band | None = None
) -> Figure | None:
    """One movement measure (e.g. median cycle time, s) per side over visits, with the
    healthy reference members' range (lowest–highest, and median) when known."""
    dates = [d for pts in by_side.values() for d, _ in pts]
    if not dates:
        return None
    x_range = _date_range(dates)
    traces = _lines(by_side)
    alt = _alt(by_side, unit)
    if band is not None:
        traces += _band_traces(band, x_range, "healthy range")
        alt += f" Healthy range {band[0]:.2f} to {band[2]:.2f}, median {band[1]:.2f}."
    layout = {
        "title": {"text": title},
        "height": 320,
        "margin": {"t": 40},
        "xaxis": _date_axis(x_range),
        "yaxis": {"title": {"text": y_title}},
    }
    return {"data": traces, "layout": layout, "alt": alt}


def phase_series(by_phase: Mapping[str, Series], bands: Mapping[str, Band]) -> Figure | None:
    """Per-phase deviation scores over visits: phase -> side -> [(ISO date, score)]; one
    colour per phase, solid / dashed per side. The healthy range per phase goes into the text
    alternative (and the table beside the chart): five overlapping bands would hide the lines.
    """
    dates = [d for sides in by_phase.values() for pts in sides.values() for d, _ in pts]
    if not dates:
        return None
    all_sides = sorted({side for sides in by_phase.values() for side in sides})
    traces = [
        {
            "type": "scatter",
            "mode": "lines+markers",
            "name": f"{phase} ({side})" if len(all_sides) > 1 else phase,
            "x": [d for d, _ in pts],
            "y": [v for _, v in pts],
            "line": {"color": visit_colour(j), "dash": "solid" if k == 0 else "dash"},
        }
        for j, (phase, sides) in enumerate(by_phase.items())
        for k, side in enumerate(all_sides)
        if (pts := sides.get(side))
    ]
    parts = [_alt(sides, phase).removesuffix(".") for phase, sides in by_phase.items() if sides]
    alt = "Deviation score within each movement phase. " + ". ".join(parts) + "."
    if bands:
        alt += (
            " Healthy range per phase: "
            + "; ".join(f"{p} {lo:.2f} to {hi:.2f}" for p, (lo, _, hi) in bands.items())
            + "."
        )
    layout = {
        "title": {"text": "Deviation score per movement phase over visits"},
        "height": 340,
        "margin": {"t": 40},
        "xaxis": _date_axis(_date_range(dates)),
        "yaxis": {"title": {"text": "score within the phase (healthy ≈ 1)"}, "rangemode": "tozero"},
    }
    return {"data": traces, "layout": layout, "alt": alt}
