"""UMAP of the frame features (DESIGN §3.5): fitted once per reference, new frames placed in it.

``fit`` embeds the healthy features (n_neighbors 20, min_dist 0.2, fixed seed, ``init="pca"``:
the default spectral init takes minutes at 100k frames). ``transform`` places new frames
against that fixed embedding, so coordinates are comparable across visits scored against one
reference version. Both take exact neighbours from the caller's k-NN index
(``reference.knn``) instead of UMAP's approximate NNDescent index, so a reference file holds
only arrays (no pickle) and only UMAP's layout step is JIT-compiled.

``umap`` (and numba) are imported on first use: the web process must not pay for them at start.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from scipy.sparse import csr_matrix

    from worker.pipeline.reference.knn import NeighbourIndex


def import_umap() -> ModuleType:
    """``import umap``, quietly, with numba's JIT cache under var/ (compiled once per machine)."""
    os.environ.setdefault("NUMBA_CACHE_DIR", str(Path("var") / "numba-cache"))
    with warnings.catch_warnings():
        # umap warns on import that TensorFlow (ParametricUMAP) is absent; not used here.
        warnings.simplefilter("ignore", ImportWarning)
        import umap

    return umap


def fit(
    features: np.ndarray,
    *,
    n_neighbors: int,
    min_dist: float,
    seed: int,
    make_index: Callable[[np.ndarray], NeighbourIndex],
) -> tuple[np.ndarray, np.ndarray]:
    """Fit UMAP on the training features, with exact neighbours and ``init="pca"``.

    Args:
        features: (M, F) features, degrees (fitted as float32, as UMAP does).
        n_neighbors: UMAP n_neighbors (at most M - 1 are used).
        min_dist: UMAP min_dist.
        seed: UMAP's random_state (a fixed seed makes the fit single-threaded).
        make_index: builds the exact k-NN index over (M, F) rows (``reference.knn.nn_index``).

    Returns:
        embedding (M, 2) float32 and (2,) the curve parameters a, b UMAP fitted for min_dist
        (``transform`` needs them).
    """
    umap = import_umap()
    features = np.ascontiguousarray(features, dtype=np.float32)
    n_nb = min(n_neighbors, len(features) - 1)
    dists, idx = make_index(features).kneighbors(features, n_nb)
    model = umap.UMAP(
        n_neighbors=n_nb,
        min_dist=min_dist,
        random_state=seed,
        init="pca",
        n_jobs=1,  # a fixed seed forces one thread anyway; saying so avoids umap's warning
        precomputed_knn=(idx.astype(np.int32), dists.astype(np.float32)),
    )
    with warnings.catch_warnings():
        # We place new points ourselves (``transform``), so no NNDescent index is needed.
        warnings.filterwarnings("ignore", message="precomputed_knn")
        coords = model.fit_transform(features)
    return np.asarray(coords, dtype=np.float32), np.array([model._a, model._b], dtype=float)


def transform(
    feats: np.ndarray,
    *,
    train_embedding: np.ndarray,
    index: NeighbourIndex,
    ab: np.ndarray,
    n_neighbors: int,
    seed: int,
) -> np.ndarray:
    """Place new frames in a fitted embedding (the embedding itself stays fixed).

    The same steps as ``umap.UMAP.transform``: fuzzy membership to the n_neighbors nearest
    training frames, weighted-mean initialisation, 100 (≤ 10,000 frames) or 30 epochs of UMAP's
    own SGD against the fixed training embedding, seeded — with exact neighbours from ``index``.

    Args:
        feats: (T, F) features, degrees.
        train_embedding: (M, 2) the training frames' coordinates from ``fit``.
        index: exact k-NN index over the (M, F) training features.
        ab: (2,) the a, b returned by ``fit``.
        n_neighbors: the n_neighbors given to ``fit`` (at most M - 1 are used).
        seed: the seed given to ``fit``.

    Returns:
        (T, 2) float coordinates; (0, 2) for no frames.
    """
    feats = np.ascontiguousarray(feats, dtype=np.float32)
    if len(feats) == 0:
        return np.zeros((0, 2))
    import_umap()
    from scipy.sparse import coo_matrix
    from sklearn.utils import check_random_state
    from umap.layouts import optimize_layout_euclidean
    from umap.umap_ import make_epochs_per_sample

    train_emb = np.ascontiguousarray(train_embedding, dtype=np.float32)
    n_train = train_emb.shape[0]
    n_nb = min(n_neighbors, n_train - 1)
    dists, idx = index.kneighbors(feats, n_nb)
    vals = fuzzy_membership(dists, n_nb)
    rows = np.repeat(np.arange(len(feats)), n_nb)
    graph = coo_matrix((vals.ravel(), (rows, idx.ravel())), shape=(len(feats), n_train)).tocsr()
    graph.eliminate_zeros()
    init = _init_from_graph(graph, train_emb)
    n_epochs = 100 if graph.shape[0] <= 10_000 else 30
    g = graph.tocoo()
    # As UMAP does: edges too weak to be sampled once in n_epochs are dropped.
    g.data[g.data < (g.data.max() / float(n_epochs))] = 0.0
    g.eliminate_zeros()
    epochs_per_sample = make_epochs_per_sample(g.data, n_epochs)
    rng_state = check_random_state(seed).randint(-(2**31) + 1, 2**31 - 1, 3)
    a, b = (float(v) for v in ab)
    coords = optimize_layout_euclidean(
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
    return np.asarray(coords, dtype=float)


def fuzzy_membership(dists: np.ndarray, k: int, n_iter: int = 64) -> np.ndarray:
    """UMAP's membership strength of a new point to each of its k nearest training points.

    ``umap.umap_.smooth_knn_dist`` + ``compute_membership_strengths`` as ``transform`` calls
    them (local connectivity 0, so rho = 0), vectorised in numpy: per row, binary-search sigma
    so that Σ_{j≥1} exp(−d_j / sigma) = log2(k), then w_j = exp(−d_j / sigma) (1 where d_j = 0).

    Args:
        dists: (T, k) sorted distances to the nearest training points.
        k: the number of neighbours UMAP was fitted with.
        n_iter: binary-search steps (UMAP's own is 64).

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


def _init_from_graph(graph: csr_matrix, train_emb: np.ndarray) -> np.ndarray:
    """Membership-weighted mean of the neighbours' coordinates (an exact match: that point)."""
    sums = np.asarray(graph.sum(axis=1)).ravel()
    init = np.asarray(graph @ train_emb) / np.where(sums > 0, sums, 1.0)[:, None]
    coo = graph.tocoo()
    exact = coo.data == 1.0
    init[coo.row[exact]] = train_emb[coo.col[exact]]
    init[sums == 0] = np.nan
    return np.ascontiguousarray(init, dtype=np.float32)
