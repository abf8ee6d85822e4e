"""What the recording page and the patient report show: rows plus Plotly figure dicts.

Figures are plain ``{"data": [...], "layout": {...}}`` dicts rendered by the locally served
plotly.js. Artifact files (angles.csv, UMAP coordinates, the healthy set's angles) are read
through small caches keyed by path and modification time, so repeated page views stay cheap.
"""

from __future__ import annotations

import csv
import json
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload

from app.config import get_settings
from app.models import Patient, Recording, ReferenceSet, RefStatus, Score, Visit

ANGLE_NAMES: tuple[str, ...] = (
    "index_mcp",
    "index_pip",
    "index_dip",
    "middle_mcp",
    "middle_pip",
    "middle_dip",
    "ring_mcp",
    "ring_pip",
    "ring_dip",
    "little_mcp",
    "little_pip",
    "little_dip",
    "thumb_mcp",
    "thumb_ip",
    "shoulder",
    "elbow",
    "wrist",
    "trunk",
)
ARM = ("shoulder", "elbow", "wrist", "trunk")
MAX_POINTS = 1500  # points per trace sent to the browser
HEALTHY_POINTS = 2500
HEALTHY_ANGLES = "healthy_angles.npz"
SIDE_COLOURS = {"MI": "#d62728", "LI": "#1f77b4", "dominant": "#2ca02c", "non-dominant": "#ff7f0e"}


def media_path(rel: str | None) -> Path | None:
    if not rel:
        return None
    p = Path(rel)
    return p if p.is_absolute() else get_settings().media_root / p


def _mtime(p: Path) -> float:
    try:
        return p.stat().st_mtime
    except OSError:
        return -1.0


@lru_cache(maxsize=256)
def _angles_cached(path: str, _mtime: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError:
        return None
    header, body = rows[0], rows[1:]
    cols = {name: i for i, name in enumerate(header)}
    idx = [cols.get(f"{n}_deg") for n in ANGLE_NAMES]
    t = np.array([float(r[0]) for r in body], dtype=np.float32)
    valid = np.array([r[1] == "1" for r in body], dtype=bool)
    vals = np.array(
        [[float(r[i]) if i is not None and r[i] else np.nan for i in idx] for r in body],
        dtype=np.float32,
    ).reshape(len(body), len(ANGLE_NAMES))
    return t, valid, vals


def read_angles(folder: Path | None) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(times (T,), valid (T,), values (T, 18) degrees) from an analysis folder, cached."""
    if folder is None:
        return None
    p = folder / "angles.csv"
    return _angles_cached(str(p), _mtime(p))


@lru_cache(maxsize=64)
def _json_cached(path: str, _mtime: float) -> dict[str, Any] | None:
    try:
        data: dict[str, Any] = json.loads(Path(path).read_text())
        return data
    except (OSError, ValueError):
        return None


def read_summary(folder: Path | None) -> dict[str, Any] | None:
    if folder is None:
        return None
    p = folder / "summary.json"
    return _json_cached(str(p), _mtime(p))


@lru_cache(maxsize=512)
def _npz_cached(path: str, _mtime: float, key: str) -> np.ndarray | None:
    try:
        with np.load(path) as z:
            return np.asarray(z[key])
    except (OSError, KeyError, ValueError):
        return None


def read_npz(path: Path | None, key: str) -> np.ndarray | None:
    if path is None:
        return None
    return _npz_cached(str(path), _mtime(path), key)


@lru_cache(maxsize=4)
def _healthy_umap_cached(path: str, _mtime: float) -> np.ndarray | None:
    from worker.jobs import load_reference

    try:
        ref = load_reference(path)
    except Exception:
        return None
    xy = np.asarray(ref.healthy_umap, dtype=np.float32)
    if len(xy) > HEALTHY_POINTS:
        xy = xy[np.random.default_rng(0).choice(len(xy), HEALTHY_POINTS, replace=False)]
    return xy


def healthy_umap(ref: ReferenceSet | None) -> np.ndarray | None:
    """The healthy frames' UMAP coordinates of a reference (a fixed subsample), cached."""
    if ref is None or not ref.artifact_path:
        return None
    p = media_path(ref.artifact_path)
    assert p is not None
    sidecar = p.parent / "healthy_umap.npy"
    if sidecar.exists():
        return _npy_cached(str(sidecar), _mtime(sidecar))
    return _healthy_umap_cached(str(p), _mtime(p))


@lru_cache(maxsize=8)
def _npy_cached(path: str, _mtime: float) -> np.ndarray:
    return np.load(path)


def healthy_angles(ref: ReferenceSet | None) -> np.ndarray | None:
    if ref is None or not ref.artifact_path:
        return None
    p = media_path(ref.artifact_path)
    assert p is not None
    return read_npz(p.parent / HEALTHY_ANGLES, "values")


def active_reference(session: Session) -> ReferenceSet | None:
    return session.scalar(select(ReferenceSet).where(ReferenceSet.status == RefStatus.active.value))


def latest_score(rec: Recording) -> Score | None:
    """The score against the active reference if there is one, else the newest."""
    if not rec.scores:
        return None
    active = [s for s in rec.scores if s.reference_set.status == RefStatus.active.value]
    return active[0] if active else max(rec.scores, key=lambda s: s.id)


def _thin(n: int, limit: int = MAX_POINTS) -> slice:
    return slice(None, None, max(1, -(-n // limit)))


def angle_series_figure(folder: Path | None) -> dict[str, Any] | None:
    data = read_angles(folder)
    if data is None:
        return None
    t, valid, vals = data
    step = _thin(len(t))
    traces = []
    for name in (*ARM, "index_mcp", "thumb_mcp"):
        i = ANGLE_NAMES.index(name)
        y = np.where(valid, vals[:, i], np.nan)[step]
        traces.append(
            {"type": "scattergl", "mode": "lines", "name": name, "x": _list(t[step]), "y": _list(y)}
        )
    layout = {
        "title": {"text": "Joint angles over time"},
        "xaxis": {"title": {"text": "time (s)"}},
        "yaxis": {"title": {"text": "degrees"}},
        "height": 360,
        "margin": {"t": 40},
    }
    return {"data": traces, "layout": layout}


def _list(a: np.ndarray) -> list[float | None]:
    """Rounded values for JSON; NaN/inf become None (null)."""
    a = np.round(np.asarray(a, dtype=np.float64), 2)
    finite = np.isfinite(a)
    if finite.all():
        return list(a.tolist())
    return [v if ok else None for v, ok in zip(a.tolist(), finite.tolist(), strict=True)]


def recording_context(session: Session, *, recording: Recording) -> dict[str, Any]:
    folder = media_path(recording.artifact_dir)
    summary = read_summary(folder) if recording.status == "done" else None
    score = latest_score(recording)
    overlays = [Path(o).name for o in (summary or {}).get("overlays", [])][:6]
    umap_fig = None
    if score is not None and recording.status == "done":
        umap_fig = umap_figure(
            session,
            reference=score.reference_set,
            points=[
                (
                    f"recording #{recording.id}",
                    recording.side or "",
                    read_npz(media_path(score.umap_path), "umap"),
                )
            ],
        )
    from app.services.recordings import is_stale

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
        "angles_fig": angle_series_figure(folder) if summary else None,
        "umap_fig": umap_fig,
        "synthetic": recording.synthetic or bool((summary or {}).get("synthetic")),
    }


def umap_figure(
    session: Session | None,
    *,
    reference: ReferenceSet | None,
    points: list[tuple[str, str, np.ndarray | None]],
    per_trace: int = MAX_POINTS,
) -> dict[str, Any] | None:
    """Healthy UMAP in grey, each (label, side, coords (n, 2)) on top (≤ per_trace points)."""
    healthy = healthy_umap(reference)
    if healthy is None and not any(p is not None for _, _, p in points):
        return None
    traces: list[dict[str, Any]] = []
    if healthy is not None:
        traces.append(
            {
                "type": "scattergl",
                "mode": "markers",
                "name": "healthy reference",
                "x": _list(healthy[:, 0]),
                "y": _list(healthy[:, 1]),
                "marker": {"size": 3, "color": "rgba(120,120,120,0.25)"},
            }
        )
    symbols = ["circle", "diamond", "square", "triangle-up", "x", "star"]
    for k, (label, side, xy) in enumerate(points):
        if xy is None or len(xy) == 0:
            continue
        xy = xy[_thin(len(xy), per_trace)]
        traces.append(
            {
                "type": "scattergl",
                "mode": "markers",
                "name": label,
                "x": _list(xy[:, 0]),
                "y": _list(xy[:, 1]),
                "marker": {
                    "size": 4,
                    "symbol": symbols[k % len(symbols)],
                    "color": SIDE_COLOURS.get(side),
                    "opacity": 0.7,
                },
            }
        )
    version = reference.version if reference else "?"
    layout = {
        "title": {"text": f"UMAP: frames on the healthy reference ({version})"},
        "height": 480,
        "xaxis": {"title": {"text": "UMAP 1"}},
        "yaxis": {"title": {"text": "UMAP 2"}},
        "margin": {"t": 40},
    }
    return {"data": traces, "layout": layout}


def patient_report(session: Session, *, patient: Patient) -> dict[str, Any]:
    """Scores and block counts per side over visits, UMAP overlay, angle distributions."""
    visits = list(
        session.scalars(
            select(Visit)
            .where(Visit.patient_id == patient.id)
            .order_by(Visit.date)
            .options(
                selectinload(Visit.recordings)
                .selectinload(Recording.scores)
                .selectinload(Score.reference_set)
            )
        )
    )
    ref = active_reference(session)
    by_side: dict[str, dict[str, list[Any]]] = {}
    umap_points: list[tuple[str, str, np.ndarray | None]] = []
    dist: dict[str, list[np.ndarray]] = {}
    versions: set[str] = set()
    table = []
    for v in visits:
        for rec in v.recordings:
            side = rec.side or rec.hand
            score = latest_score(rec)
            d = by_side.setdefault(side, {"date": [], "score": [], "blocks": [], "bdate": []})
            if score is not None and score.ratio is not None:
                d["date"].append(v.date.isoformat())
                d["score"].append(round(score.ratio, 3))
                versions.add(score.reference_version)
            if rec.block_count is not None:
                d["bdate"].append(v.date.isoformat())
                d["blocks"].append(rec.block_count)
            if score is not None and score.umap_path:
                umap_points.append(
                    (
                        f"{v.date.isoformat()} {side}",
                        side,
                        read_npz(media_path(score.umap_path), "umap"),
                    )
                )
            data = read_angles(media_path(rec.artifact_dir)) if rec.status == "done" else None
            if data is not None:
                valid = data[2][data[1]]
                dist.setdefault(side, []).append(valid[_thin(len(valid), 400)])
            table.append({"visit": v, "rec": rec, "score": score})
    score_traces, block_traces = [], []
    for side, d in sorted(by_side.items()):
        colour = SIDE_COLOURS.get(side)
        score_traces.append(
            {
                "type": "scatter",
                "mode": "lines+markers",
                "name": side,
                "x": d["date"],
                "y": d["score"],
                "line": {"color": colour},
            }
        )
        block_traces.append(
            {
                "type": "scatter",
                "mode": "lines+markers",
                "name": side,
                "x": d["bdate"],
                "y": d["blocks"],
                "line": {"color": colour},
            }
        )
    span = [visits[0].date.isoformat(), visits[-1].date.isoformat()] if visits else []
    healthy_line = {
        "type": "scatter",
        "mode": "lines",
        "name": "healthy ≈ 1",
        "x": span,
        "y": [1, 1],
        "line": {"dash": "dot", "color": "grey"},
    }
    score_fig = {
        "data": [*score_traces, healthy_line],
        "layout": {
            "title": {"text": "Deviation score per side over visits"},
            "height": 340,
            "yaxis": {"title": {"text": "score (D / B)"}, "rangemode": "tozero"},
            "margin": {"t": 40},
        },
    }
    block_fig = {
        "data": block_traces,
        "layout": {
            "title": {"text": "Blocks moved per side over visits"},
            "height": 340,
            "yaxis": {"title": {"text": "blocks / 60 s"}, "rangemode": "tozero"},
            "margin": {"t": 40},
        },
    }
    return {
        "visits": visits,
        "table": table,
        "reference": ref,
        "versions": sorted(versions),
        "score_fig": score_fig,
        "block_fig": block_fig,
        "umap_fig": umap_figure(session, reference=ref, points=umap_points, per_trace=300),
        "dist_fig": distribution_figure(dist, healthy_angles(ref)),
    }


def distribution_figure(
    patient: dict[str, list[np.ndarray]], healthy: np.ndarray | None
) -> dict[str, Any] | None:
    """Box plots per angle (valid frames): healthy vs each side of this patient.

    Quartiles and 5th/95th-percentile whiskers are computed here, so the page carries a few
    numbers per box rather than every frame.
    """
    if not patient and healthy is None:
        return None
    names = [*ARM, "index_mcp", "index_pip", "middle_mcp", "thumb_mcp", "thumb_ip"]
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
        with np.errstate(all="ignore"):
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                q = np.nanpercentile(sub, [5, 25, 50, 75, 95], axis=0)
        traces.append(
            {
                "type": "box",
                "name": label,
                "x": names,
                "q1": _list(q[1]),
                "median": _list(q[2]),
                "q3": _list(q[3]),
                "lowerfence": _list(q[0]),
                "upperfence": _list(q[4]),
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


def reference_figures(ref: ReferenceSet) -> dict[str, Any]:
    """Explained variance, the healthy score distribution and the healthy UMAP of a version."""
    out: dict[str, Any] = {"ev_fig": None, "scores_fig": None, "umap_fig": None}
    ev = (ref.explained_variance or {}).get("ratio") or []
    if ev:
        cum = np.cumsum(ev).tolist()
        out["ev_fig"] = {
            "data": [
                {"type": "bar", "name": "per component", "x": list(range(1, len(ev) + 1)), "y": ev},
                {
                    "type": "scatter",
                    "name": "cumulative",
                    "x": list(range(1, len(ev) + 1)),
                    "y": cum,
                },
            ],
            "layout": {
                "title": {"text": "PCA explained variance (finger angles)"},
                "height": 300,
                "margin": {"t": 40},
            },
        }
    if ref.artifact_path:
        from worker.jobs import load_reference

        try:
            model = load_reference(str(ref.artifact_path))
            hs = np.asarray(model.healthy_scores, dtype=float).ravel()
            out["scores_fig"] = {
                "data": [
                    {
                        "type": "histogram",
                        "x": _list(hs),
                        "nbinsx": 30,
                        "name": "healthy recordings",
                    }
                ],
                "layout": {
                    "title": {"text": "Healthy leave-subject-out scores"},
                    "height": 300,
                    "margin": {"t": 40},
                    "xaxis": {"title": {"text": "score"}},
                },
            }
        except Exception:
            out["scores_fig"] = None
        out["umap_fig"] = umap_figure(None, reference=ref, points=[])
    return out
