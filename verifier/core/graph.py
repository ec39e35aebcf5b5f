"""Graph facts of a Markov chain's matrix (which states reach which), in scipy: exact, no numbers
involved. Shared by the independent solver (twinguard.verifier.planning.solve) and the inductive bounds
(twinguard.verifier.core.inductive)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order


def can_reach(P: sp.csr_matrix, target: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """States (inside ``allowed``, or in ``target``) with a positive-probability path to ``target``:
    a breadth-first search backwards from a virtual node joined to every target state."""
    n = P.shape[0]
    A = P.tocoo()
    ok = allowed | target
    keep = (A.data != 0) & ok[A.row] & ok[A.col] & ~target[A.row]
    targets = np.flatnonzero(target)
    src = np.concatenate([A.col[keep], np.full(len(targets), n)])  # reversed edges v -> u
    dst = np.concatenate([A.row[keep], targets])
    G = sp.csr_matrix((np.ones(len(src), dtype=np.int8), (src, dst)), shape=(n + 1, n + 1))
    order = breadth_first_order(G, n, directed=True, return_predecessors=False)
    reach = np.zeros(n + 1, dtype=bool)
    reach[order] = True
    return reach[:n]


def almost_surely_reaching(P: sp.csr_matrix, target: np.ndarray) -> np.ndarray:
    """States from which ``target`` is reached with probability 1 (targets included): those that
    cannot get, outside the target, to a state from which the target is unreachable."""
    n = P.shape[0]
    doomed = ~can_reach(P, target, np.ones(n, dtype=bool))
    if not doomed.any():
        return np.ones(n, dtype=bool)
    return ~can_reach(P, doomed, ~target)


def reachable_from(P: sp.csr_matrix, start: int) -> np.ndarray:
    """bool[S]: the states with a positive-probability path from ``start`` (itself included): a set
    closed under successors, so a chain restricted to it keeps every value at ``start``."""
    G = P.copy()
    G.eliminate_zeros()
    mask = np.zeros(P.shape[0], dtype=bool)
    mask[breadth_first_order(G, int(start), directed=True, return_predecessors=False)] = True
    return mask
