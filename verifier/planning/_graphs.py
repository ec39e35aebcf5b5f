"""Vectorised index and graph helpers the planners share: concatenated ranges (the rows of a set
of states, the entries of a set of rows) and the longest path of each node of a graph to a node
without successors (the levels of an acyclic graph)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def ranges(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The concatenation of range(lo[i], hi[i]), vectorised."""
    counts = np.asarray(hi, dtype=np.int64) - lo
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    return np.repeat(lo - starts, counts) + np.arange(int(counts.sum()), dtype=np.int64)


def heights(graph: sp.csr_matrix) -> np.ndarray | None:
    """Each node's longest path to a node without successors (peeled level by level, each edge
    touched once), or None when the graph has a cycle. Duplicate entries count once per entry:
    pass a graph with summed duplicates."""
    remaining = np.diff(graph.indptr).astype(np.int64)
    preds = graph.T.tocsr()
    height = np.full(graph.shape[0], -1, dtype=np.int64)
    frontier = np.flatnonzero(remaining == 0)
    level = 0
    while frontier.size:
        height[frontier] = level
        touched, counts = np.unique(
            preds.indices[ranges(preds.indptr[frontier], preds.indptr[frontier + 1])], return_counts=True
        )
        remaining[touched] -= counts
        frontier = touched[remaining[touched] == 0]
        level += 1
    return None if np.any(height < 0) else height
