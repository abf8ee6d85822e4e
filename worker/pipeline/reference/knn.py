"""The exact nearest-neighbour index every reference step searches (distances, B, UMAP)."""

from __future__ import annotations

from typing import Protocol

import numpy as np


class NeighbourIndex(Protocol):
    """What the pipeline asks of a fitted k-NN index (sklearn ``NearestNeighbors``)."""

    def kneighbors(self, x: np.ndarray, n_neighbors: int, /) -> tuple[np.ndarray, np.ndarray]:
        """(Q, F) queries -> distances (Q, n) ascending and row indices (Q, n) into the fit set."""
        ...


def nn_index(x: np.ndarray) -> NeighbourIndex:
    """Exact Euclidean k-NN index over (N, F) rows; queries run on every core (threads).

    A kd-tree is exact, so B and every score are reproducible; it is also the fastest exact
    index at 13 dimensions.
    """
    from sklearn.neighbors import NearestNeighbors

    index: NeighbourIndex = NearestNeighbors(algorithm="kd_tree", leaf_size=40, n_jobs=-1).fit(x)
    return index
