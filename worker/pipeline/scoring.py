"""Stage 5b, scoring one recording against a healthy reference (DESIGN §3.5, paper Table 2).

For each valid frame: its 13-value feature through the reference's PCA, then the mean Euclidean
distance to its k = 15 nearest healthy frames. D = the mean over the recording's valid frames;
score = D / B, B the reference's leave-subject-out baseline (healthy ≈ 1, larger = further from
healthy movement); percentile = where the score falls among the healthy recordings' own
leave-subject-out scores. UMAP coordinates place each frame against the reference's fixed
embedding, so they are comparable across visits scored against one version.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from worker.pipeline.artifacts import AngleTable
from worker.pipeline.kinematics import N_ANGLES
from worker.pipeline.reference import Reference, _umap_module, project

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ScoreResult:
    """The deviation score of one recording.

    Attributes:
        scorable: False when the recording has too few valid frames; then score, D and
            percentile are None and ``reason`` says why.
        reason: "" when scorable, else one plain sentence.
        score: D / B (dimensionless), or None.
        D: mean over valid frames of the mean distance to the k nearest healthy frames
            (feature units: degrees), or None.
        B: the reference's baseline (degrees).
        percentile: 0-100, share of healthy recordings whose own score is below this one
            (ties count half), or None.
        frames_used: valid frames scored.
        reference_version: the version scored against.
        umap: (frames_used, 2) UMAP coordinates of the frames used.
        frame_index: (frames_used,) frame numbers (rows of the angle table) of those frames.
        frame_distance: (frames_used,) each frame's mean k-NN distance, degrees.
        frames_total: rows in the angle table.
        synthetic_reference: the reference was built from synthetic data.
    """

    scorable: bool
    reason: str
    score: float | None
    D: float | None
    B: float
    percentile: float | None
    frames_used: int
    reference_version: str
    umap: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    frame_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    frame_distance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    frames_total: int = 0
    synthetic_reference: bool = False

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dict without the per-frame arrays."""
        return {
            "scorable": self.scorable,
            "reason": self.reason,
            "score": _r(self.score, 4),
            "D": _r(self.D, 4),
            "B": _r(self.B, 4),
            "percentile": _r(self.percentile, 1),
            "frames_used": self.frames_used,
            "frames_total": self.frames_total,
            "reference_version": self.reference_version,
            "synthetic_reference": self.synthetic_reference,
        }


def _r(x: float | None, nd: int) -> float | None:
    return None if x is None else round(float(x), nd)


def features(values_18: np.ndarray, ref: Reference) -> np.ndarray:
    """Frame features: [finger PCs, shoulder, elbow, wrist, trunk].

    Args:
        values_18: (T, 18) angles in degrees, ANGLE_NAMES order.
        ref: supplies pca_mean (14,) and pca_components (n_components, 14).

    Returns:
        (T, n_components + 4) degrees, unscaled — (T, 13) with the default 9 PCs.
    """
    return project(values_18, ref.pca_mean, ref.pca_components)


def knn_distance(feats: np.ndarray, ref: Reference) -> np.ndarray:
    """(T, F) features -> (T,) mean Euclidean distance to the k nearest healthy frames."""
    feats = np.asarray(feats, dtype=float)
    if len(feats) == 0:
        return np.zeros(0)
    k = min(ref.params.k, ref.n_frames)
    dist, _ = ref.knn_index().kneighbors(feats, k)
    return np.asarray(dist.mean(axis=1))


def percentile_of(score: float, healthy_scores: np.ndarray) -> float:
    """Percent of healthy scores below ``score``, ties counted half (0-100)."""
    h = np.asarray(healthy_scores, dtype=float)
    if h.size == 0:
        return math.nan
    return float(100.0 * ((h < score).sum() + 0.5 * (h == score).sum()) / h.size)


def umap_transform(feats: np.ndarray, ref: Reference) -> np.ndarray:
    """Place new frames in the reference's UMAP embedding (the embedding stays fixed).

    The same steps as ``umap.UMAP.transform`` (fuzzy membership to the n_neighbors nearest
    training frames, weighted-mean initialisation, 100 / 30 epochs of UMAP's own SGD against
    the fixed training embedding, seeded), with exact neighbours from sklearn instead of an
    NNDescent index, so the reference file holds only arrays (no pickle) and only UMAP's
    single-threaded layout step is JIT-compiled (once per process, see ``warm_up``).

    Args:
        feats: (T, F) features, degrees.
        ref: the reference.

    Returns:
        (T, 2) float UMAP coordinates.
    """
    feats = np.ascontiguousarray(feats, dtype=np.float32)
    if len(feats) == 0:
        return np.zeros((0, 2))
    _umap_module()  # sets the numba cache and imports umap quietly
    from scipy.sparse import coo_matrix
    from sklearn.utils import check_random_state
    from umap.layouts import optimize_layout_euclidean
    from umap.umap_ import make_epochs_per_sample

    train_emb = np.ascontiguousarray(ref.healthy_umap, dtype=np.float32)
    n_train = train_emb.shape[0]
    n_nb = min(ref.params.umap_neighbors, n_train - 1)
    dists, idx = ref.umap_index().kneighbors(feats, n_nb)
    vals = fuzzy_membership(dists, n_nb)
    rows = np.repeat(np.arange(len(feats)), n_nb)
    graph = coo_matrix((vals.ravel(), (rows, idx.ravel())), shape=(len(feats), n_train)).tocsr()
    graph.eliminate_zeros()
    init = _init_from_graph(graph, train_emb)
    n_epochs = 100 if graph.shape[0] <= 10_000 else 30
    g = graph.tocoo()
    g.data[g.data < (g.data.max() / float(n_epochs))] = 0.0
    g.eliminate_zeros()
    epochs_per_sample = make_epochs_per_sample(g.data, n_epochs)
    rng_state = check_random_state(ref.params.seed).randint(-(2**31) + 1, 2**31 - 1, 3)
    a, b = (float(v) for v in ref.umap_ab)
    emb = optimize_layout_euclidean(
        init,
        train_emb.copy(),
        g.row,
        g.col,
        n_epochs,
        n_train,
        epochs_per_sample,
        a,
        b,
        rng_state.astype(np.int64),
        1.0,  # repulsion strength (UMAP default)
        1.0 / 4.0,  # UMAP's transform uses a quarter of the initial learning rate
        5.0,  # negative sample rate (UMAP default)
        parallel=False,
        verbose=False,
        tqdm_kwds={"disable": True},
    )
    return np.asarray(emb, dtype=float)


def fuzzy_membership(dists: np.ndarray, k: int, n_iter: int = 64) -> np.ndarray:
    """UMAP's membership strength of a new point to each of its k nearest training points.

    ``umap.umap_.smooth_knn_dist`` + ``compute_membership_strengths`` as ``transform`` calls
    them (local connectivity 0, so rho = 0), vectorised in numpy: per row, binary-search sigma
    so that Σ_{j≥1} exp(−d_j / sigma) = log2(k), then w_j = exp(−d_j / sigma) (1 where d_j = 0).

    Args:
        dists: (T, k) sorted distances to the nearest training points.
        k: the number of neighbours UMAP was fitted with.

    Returns:
        (T, k) weights in (0, 1].
    """
    d = np.asarray(dists, dtype=np.float64)
    target = np.log2(k)
    tail = d[:, 1:]
    n = len(d)
    lo, hi, mid = np.zeros(n), np.full(n, np.inf), np.ones(n)
    done = np.zeros(n, dtype=bool)
    for _ in range(n_iter):
        with np.errstate(over="ignore"):
            psum = np.where(tail > 0, np.exp(-tail / mid[:, None]), 1.0).sum(axis=1)
        done |= np.abs(psum - target) < 1e-5
        above = ~done & (psum > target)
        below = ~done & ~(psum > target)
        hi = np.where(above, mid, hi)
        lo = np.where(below, mid, lo)
        halve = (lo + hi) / 2.0
        mid = np.where(above, halve, np.where(below, np.where(np.isinf(hi), mid * 2.0, halve), mid))
        if done.all():
            break
    sigma = np.maximum(mid, 1e-3 * d.mean()) if d.size else mid
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where((d <= 0) | (sigma[:, None] == 0), 1.0, np.exp(-d / sigma[:, None]))
    return np.asarray(w)


def _init_from_graph(graph: Any, train_emb: np.ndarray) -> np.ndarray:
    """Membership-weighted mean of the neighbours' coordinates (an exact match: that point)."""
    sums = np.asarray(graph.sum(axis=1)).ravel()
    init = np.asarray(graph @ train_emb) / np.where(sums > 0, sums, 1.0)[:, None]
    coo = graph.tocoo()
    exact = coo.data == 1.0
    init[coo.row[exact]] = train_emb[coo.col[exact]]
    init[sums == 0] = np.nan
    return np.ascontiguousarray(init, dtype=np.float32)


def score_recording(table: AngleTable, ref: Reference) -> ScoreResult:
    """Score one recording's angles against ``ref``.

    Args:
        table: angles.csv read back; values (T, 18) degrees, valid (T,) bool.
        ref: a healthy reference version.

    Returns:
        ScoreResult; not scorable (never a number) with fewer than
        ``ref.params.min_valid_frames`` valid frames.
    """
    values = np.asarray(table.values, dtype=float)
    if values.ndim != 2 or values.shape[1] != N_ANGLES:
        raise ValueError(f"angles must be (T, {N_ANGLES}), got {values.shape}")
    ok = np.asarray(table.valid, dtype=bool) & np.isfinite(values).all(axis=1)
    used = np.flatnonzero(ok)
    need = ref.params.min_valid_frames
    if used.size < need:
        return ScoreResult(
            scorable=False,
            reason=(
                f"Only {used.size} of {len(values)} frames have the tested hand and arm fully "
                f"tracked; at least {need} are needed for a score. Re-record with the hand and "
                "arm in view."
            ),
            score=None,
            D=None,
            percentile=None,
            frames_used=int(used.size),
            B=ref.B,
            reference_version=ref.version,
            frames_total=len(values),
            synthetic_reference=ref.synthetic,
        )
    feats = features(values[used], ref)
    dist = knn_distance(feats, ref)
    D = float(dist.mean())
    score = D / ref.B
    coords = umap_transform(feats, ref)
    log.info("scored %d frames: D=%.3f B=%.3f score=%.3f", used.size, D, ref.B, score)
    return ScoreResult(
        scorable=True,
        reason="",
        score=score,
        D=D,
        percentile=percentile_of(score, ref.healthy_scores),
        frames_used=int(used.size),
        umap=coords,
        frame_index=used,
        frame_distance=dist,
        B=ref.B,
        reference_version=ref.version,
        frames_total=len(values),
        synthetic_reference=ref.synthetic,
    )


def warm_up(ref: Reference) -> None:
    """Build the k-NN indexes and JIT-compile UMAP's layout code (seconds, once per process)."""
    ref.knn_index()
    umap_transform(ref.healthy_features[ref.umap_fit_rows[: ref.params.umap_neighbors + 2]], ref)
