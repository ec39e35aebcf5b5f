"""The independent solver behind every certificate: values of a Markov chain recomputed from its
exported matrix with scipy (graph analysis, then a direct sparse solve) -- no Storm code involved."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import breadth_first_order


def can_reach(P: sp.spmatrix, target: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """States (inside ``allowed``, or in ``target``) with a positive-probability path to ``target``:
    a breadth-first search backwards from a virtual node joined to every target state."""
    n = P.shape[0]
    A = P.tocoo()
    ok = allowed | target
    keep = (A.data != 0) & ok[A.row] & ok[A.col] & ~target[A.row]
    targets = np.flatnonzero(target)
    src = np.concatenate([A.col[keep], np.full(len(targets), n)])     # reversed edges v -> u
    dst = np.concatenate([A.row[keep], targets])
    G = sp.csr_matrix((np.ones(len(src), dtype=np.int8), (src, dst)), shape=(n + 1, n + 1))
    order = breadth_first_order(G, n, directed=True, return_predecessors=False)
    reach = np.zeros(n + 1, dtype=bool)
    reach[order] = True
    return reach[:n]


def reach_probability(P: sp.csr_matrix, target: np.ndarray, avoid: np.ndarray) -> np.ndarray:
    """P(avoid U target) per state of a DTMC, by a direct sparse solve."""
    allowed = ~avoid & ~target
    can = can_reach(P, target, allowed)
    x = np.zeros(P.shape[0])
    x[target] = 1.0
    maybe = can & ~target
    if maybe.any():
        A = sp.identity(int(maybe.sum()), format="csc") - P[maybe][:, maybe].tocsc()
        b = np.asarray(P[maybe][:, target].sum(axis=1)).ravel()
        x[maybe] = spla.spsolve(A, b) if A.shape[0] > 1 else b / A.toarray()[0, 0]
    return x


def expected_reward(P: sp.csr_matrix, reward: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Expected total reward until ``target`` (infinite where the target is not reached almost surely)."""
    n = P.shape[0]
    everything = np.ones(n, dtype=bool)
    reaches = can_reach(P, target, everything)
    # states that can get to a state that cannot reach the target have P(reach) < 1
    doomed = ~reaches
    unsure = can_reach(P, doomed, ~target) if doomed.any() else doomed
    e = np.zeros(n)
    e[unsure] = np.inf
    solve = ~target & ~unsure
    if solve.any():
        A = sp.identity(int(solve.sum()), format="csc") - P[solve][:, solve].tocsc()
        b = reward[solve]
        e[solve] = spla.spsolve(A, b) if A.shape[0] > 1 else b / A.toarray()[0, 0]
    return e
