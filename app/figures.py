"""Plotly figures as plain ``{"data": [...], "layout": {...}}`` dicts, from numpy arrays.

Pure functions: no database, no files. The pages hand these to the locally served plotly.js;
values are rounded and thinned here so a page carries at most a few thousand points per trace.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from worker.pipeline.kinematics import ANGLE_NAMES, ARM_ANGLES

Figure = dict[str, Any]
Points = tuple[str, str, np.ndarray | None]  # (label, side, UMAP coordinates (n, 2))

MAX_POINTS = 1500  # points per trace sent to the browser
SIDE_COLOURS = {"MI": "#d62728", "LI": "#1f77b4", "dominant": "#2ca02c", "non-dominant": "#ff7f0e"}
SERIES_ANGLES = (*ARM_ANGLES, "index_mcp", "thumb_mcp")
DISTRIBUTION_ANGLES = (*ARM_ANGLES, "index_mcp", "index_pip", "middle_mcp", "thumb_mcp", "thumb_ip")
_SYMBOLS = ("circle", "diamond", "square", "triangle-up", "x", "star")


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


def angle_series(times_s: np.ndarray, values: np.ndarray, valid: np.ndarray) -> Figure:
    """Arm angles plus two finger angles over time; invalid frames are gaps.

    Args:
        times_s: (T,) seconds; values: (T, 18) degrees in ANGLE_NAMES order; valid: (T,) bool.
    """
    step = thin(len(times_s))
    traces = []
    for name in SERIES_ANGLES:
        y = np.where(valid, values[:, ANGLE_NAMES.index(name)], np.nan)[step]
        traces.append(
            {
                "type": "scattergl",
                "mode": "lines",
                "name": name,
                "x": to_list(times_s[step]),
                "y": to_list(y),
            }
        )
    layout = _layout(
        "Joint angles over time",
        360,
        xaxis={"title": {"text": "time (s)"}},
        yaxis={"title": {"text": "degrees"}},
    )
    return {"data": traces, "layout": layout}


def umap_overlay(
    healthy: np.ndarray | None,
    points: Sequence[Points],
    *,
    version: str,
    per_trace: int = MAX_POINTS,
) -> Figure | None:
    """The healthy UMAP (M, 2) in grey, each (label, side, coords (n, 2)) on top.

    None when there is nothing to draw; each overlay keeps at most ``per_trace`` points.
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
        marker = {
            "size": 4,
            "symbol": _SYMBOLS[k % len(_SYMBOLS)],
            "color": SIDE_COLOURS.get(side),
            "opacity": 0.7,
        }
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
        "xaxis": {"title": {"text": "UMAP 1"}},
        "yaxis": {"title": {"text": "UMAP 2"}},
        "margin": {"t": 40},
    }
    return {"data": traces, "layout": layout}


def _side_lines(
    by_side: Mapping[str, tuple[Sequence[str], Sequence[Any]]],
) -> list[dict[str, Any]]:
    return [
        {
            "type": "scatter",
            "mode": "lines+markers",
            "name": side,
            "x": list(x),
            "y": list(y),
            "line": {"color": SIDE_COLOURS.get(side)},
        }
        for side, (x, y) in sorted(by_side.items())
    ]


def scores_over_visits(
    by_side: dict[str, tuple[list[str], list[float]]], span: list[str]
) -> Figure:
    """Score per side (side -> (ISO dates, scores)) with the healthy line at 1 over ``span``."""
    healthy_line = {
        "type": "scatter",
        "mode": "lines",
        "name": "healthy ≈ 1",
        "x": span,
        "y": [1, 1],
        "line": {"dash": "dot", "color": "grey"},
    }
    layout = _layout(
        "Deviation score per side over visits",
        340,
        yaxis={"title": {"text": "score (D / B)"}, "rangemode": "tozero"},
    )
    return {"data": [*_side_lines(by_side), healthy_line], "layout": layout}


def blocks_over_visits(by_side: dict[str, tuple[list[str], list[int]]]) -> Figure:
    """Blocks moved per side (side -> (ISO dates, counts))."""
    layout = _layout(
        "Blocks moved per side over visits",
        340,
        yaxis={"title": {"text": "blocks / 60 s"}, "rangemode": "tozero"},
    )
    return {"data": _side_lines(by_side), "layout": layout}


def angle_distributions(
    patient: dict[str, list[np.ndarray]], healthy: np.ndarray | None
) -> Figure | None:
    """Box plots per angle: healthy (N, 18) vs each side's valid frames (side -> [(n, 18)]).

    Quartiles and 5th/95th-percentile whiskers are computed here, so the page carries a few
    numbers per box rather than every frame.
    """
    if not patient and healthy is None:
        return None
    names = list(DISTRIBUTION_ANGLES)
    cols = [ANGLE_NAMES.index(n) for n in names]
    groups: list[tuple[str, np.ndarray, str | None]] = []
    if healthy is not None and len(healthy):
        groups.append(("healthy", healthy, "#7f7f7f"))
    for side, arrays in sorted(patient.items()):
        if arrays:
            groups.append((side, np.concatenate(arrays), SIDE_COLOURS.get(side)))
    traces = []
    for label, vals, colour in groups:
        sub = vals[:, cols].astype(np.float64)
        if not np.isfinite(sub).any():
            continue
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN column is a gap
            q = np.nanpercentile(sub, [5, 25, 50, 75, 95], axis=0)
        traces.append(
            {
                "type": "box",
                "name": label,
                "x": names,
                "q1": to_list(q[1]),
                "median": to_list(q[2]),
                "q3": to_list(q[3]),
                "lowerfence": to_list(q[0]),
                "upperfence": to_list(q[4]),
                "marker": {"color": colour},
            }
        )
    layout = {
        "title": {"text": "Joint-angle distributions vs healthy (5–95 %)"},
        "boxmode": "group",
        "height": 420,
        "yaxis": {"title": {"text": "degrees"}},
        "margin": {"t": 40},
    }
    return {"data": traces, "layout": layout}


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
        "layout": _layout("PCA explained variance (finger angles)", 300),
    }


def healthy_scores(scores: np.ndarray) -> Figure:
    """Histogram of the healthy recordings' leave-subject-out scores (N,)."""
    trace = {
        "type": "histogram",
        "x": to_list(np.asarray(scores, dtype=float).ravel()),
        "nbinsx": 30,
        "name": "healthy recordings",
    }
    layout = _layout("Healthy leave-subject-out scores", 300, xaxis={"title": {"text": "score"}})
    return {"data": [trace], "layout": layout}
