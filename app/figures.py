"""Plotly figures as plain ``{"data": [...], "layout": {...}}`` dicts, from numpy arrays.

Pure functions: no database, no files. The pages hand these to the locally served plotly.js;
values are rounded and thinned here so a page carries at most a few thousand points per trace.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from app.angle_labels import LABELS
from worker.pipeline.kinematics import ANGLE_NAMES, ARM_ANGLES

Figure = dict[str, Any]
Points = tuple[str, str, np.ndarray | None]  # (label, side, UMAP coordinates (n, 2))

MAX_POINTS = 1500  # points per trace sent to the browser
SERIES_POINTS = 800  # per angle over time: 18 traces, ≥ 10 Hz for a 60 s test (cycles ~1 Hz)
SIDE_COLOURS = {"MI": "#d62728", "LI": "#1f77b4", "dominant": "#2ca02c", "non-dominant": "#ff7f0e"}
SERIES_ANGLES = (*ARM_ANGLES, "index_mcp", "thumb_mcp")
_SYMBOLS = ("circle", "diamond", "square", "triangle-up", "x", "star")
_SIDE_SYMBOLS = {"MI": "circle", "LI": "diamond", "dominant": "square", "non-dominant": "x"}


def thin(n: int, limit: int = MAX_POINTS) -> slice:
    """A stride that keeps at most ``limit`` of ``n`` items."""
    return slice(None, None, max(1, -(-n // limit)))


def to_list(a: np.ndarray) -> list[float | None]:
    """Rounded values for JSON; NaN/inf become None (null)."""
    a = np.round(np.asarray(a, dtype=np.float64), 2)
    finite = np.isfinite(a)
    if finite.all():
        return list(a.tolist())
    return [v if ok else None for v, ok in zip(a.tolist(), finite.tolist(), strict=True)]


def _layout(title: str, height: int, **extra: Any) -> dict[str, Any]:
    return {"title": {"text": title}, "height": height, **extra, "margin": {"t": 40}}


UNCALIBRATED_TRUNK = "trunk lean from the camera axis (uncalibrated, not from gravity)"


def angle_series(
    times_s: np.ndarray, values: np.ndarray, valid: np.ndarray, calibrated: bool = True
) -> Figure:
    """All 18 angles over time; invalid frames are gaps. The arm angles and two finger angles
    are shown, the other finger angles one click away in the legend.

    Args:
        times_s: (T,) seconds; values: (T, 18) degrees in ANGLE_NAMES order; valid: (T,) bool.
        calibrated: False names the trunk angle for what it then is (``UNCALIBRATED_TRUNK``).
    """
    labels = dict(LABELS, **({} if calibrated else {"trunk": UNCALIBRATED_TRUNK}))
    step = thin(len(times_s), SERIES_POINTS)
    traces = []
    for name in (*SERIES_ANGLES, *(n for n in ANGLE_NAMES if n not in SERIES_ANGLES)):
        y = np.where(valid, values[:, ANGLE_NAMES.index(name)], np.nan)[step]
        trace = {
            "type": "scattergl",
            "mode": "lines",
            "name": labels[name],
            "x": to_list(times_s[step]),
            "y": to_list(y),
        }
        if name not in SERIES_ANGLES:
            trace["visible"] = "legendonly"
        traces.append(trace)
    layout = _layout(
        "Joint angles over time (select an angle in the legend to show or hide it)",
        420,
        xaxis={"title": {"text": "time (s)"}},
        yaxis={"title": {"text": "degrees (0 = straight)"}},
    )
    alt = (
        f"18 angles over {float(times_s[-1]) if len(times_s) else 0:.0f} s; shown: "
        f"{', '.join(labels[n] for n in SERIES_ANGLES)}; the full table is in angles.csv."
    )
    return {"data": traces, "layout": layout, "alt": alt}


def umap_overlay(
    healthy: np.ndarray | None,
    points: Sequence[Points],
    *,
    version: str,
    per_trace: int = MAX_POINTS,
    colours: Sequence[str | None] | None = None,
) -> Figure | None:
    """The healthy UMAP (M, 2) in grey, each (label, side, coords (n, 2)) on top.

    None when there is nothing to draw; each overlay keeps at most ``per_trace`` points.
    ``colours`` (one per point set) overrides the colour by side, e.g. one colour per visit;
    the marker symbol then tells the sides apart.
    """
    if healthy is None and not any(xy is not None for _, _, xy in points):
        return None
    traces: list[dict[str, Any]] = []
    if healthy is not None:
        traces.append(
            {
                "type": "scattergl",
                "mode": "markers",
                "name": "healthy reference",
                "x": to_list(healthy[:, 0]),
                "y": to_list(healthy[:, 1]),
                "marker": {"size": 3, "color": "rgba(120,120,120,0.25)"},
            }
        )
    for k, (label, side, xy) in enumerate(points):
        if xy is None or len(xy) == 0:
            continue
        xy = xy[thin(len(xy), per_trace)]
        colour = colours[k] if colours is not None else SIDE_COLOURS.get(side)
        symbol = _SIDE_SYMBOLS.get(side, "circle") if colours is not None else _SYMBOLS[k % 6]
        marker = {"size": 4, "symbol": symbol, "color": colour, "opacity": 0.7}
        traces.append(
            {
                "type": "scattergl",
                "mode": "markers",
                "name": label,
                "x": to_list(xy[:, 0]),
                "y": to_list(xy[:, 1]),
                "marker": marker,
            }
        )
    layout = {
        "title": {"text": f"UMAP: frames on the healthy reference ({version})"},
        "height": 480,
        "xaxis": {"title": {"text": "UMAP 1 (unitless)"}},
        "yaxis": {"title": {"text": "UMAP 2 (unitless)"}},
        "legend": {"itemsizing": "constant"},
        "margin": {"t": 40},
    }
    shown = [p[0] for p in points if p[2] is not None and len(p[2])]
    alt = (
        f"Map of movement frames: {len(shown)} recording(s) ({', '.join(shown) or 'none'}) over "
        f"{'the grey cloud of healthy frames' if healthy is not None else 'no healthy frames'}. "
        "Nearby points are similar postures; the axes have no unit."
    )
    return {"data": traces, "layout": layout, "alt": alt}


def explained_variance(ratio: Sequence[float]) -> Figure | None:
    """PCA explained-variance ratio per component, with its cumulative sum."""
    if not ratio:
        return None
    x = list(range(1, len(ratio) + 1))
    return {
        "data": [
            {"type": "bar", "name": "per component", "x": x, "y": list(ratio)},
            {"type": "scatter", "name": "cumulative", "x": x, "y": np.cumsum(ratio).tolist()},
        ],
        "layout": _layout(
            "PCA explained variance (finger angles)",
            300,
            xaxis={"title": {"text": "principal component"}, "dtick": 1},
            yaxis={"title": {"text": "fraction of finger-angle variance"}, "rangemode": "tozero"},
        ),
        "alt": f"{len(ratio)} components; together they explain {100 * sum(ratio):.0f} % of "
        "the healthy finger-angle variance.",
    }


def healthy_scores(scores: np.ndarray) -> Figure:
    """Histogram of the healthy recordings' leave-subject-out scores (N,)."""
    trace = {
        "type": "histogram",
        "x": to_list(np.asarray(scores, dtype=float).ravel()),
        "nbinsx": 30,
        "name": "healthy recordings",
    }
    layout = _layout(
        "Healthy leave-subject-out scores",
        300,
        xaxis={"title": {"text": "score (D / B, unitless)"}},
        yaxis={"title": {"text": "healthy recordings"}},
    )
    return {"data": [trace], "layout": layout, "alt": f"{np.size(scores)} healthy recordings."}
