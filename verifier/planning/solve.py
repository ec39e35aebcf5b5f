"""The independent solver behind every certificate: values of a Markov chain recomputed from its
exported matrix with scipy (graph analysis, then a direct sparse solve) -- no Storm code involved."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from twinguard.verifier.core.graph import almost_surely_reaching, can_reach

__all__ = ["can_reach", "reach_probability", "expected_reward"]


def reach_probability(P: sp.csr_matrix, target: np.ndarray, avoid: np.ndarray) -> np.ndarray:
    """P(!avoid U target) per state of a DTMC: 0 and 1 decided on the graph (exact), the rest by a
    direct sparse solve.

    The probability-1 states must come from the graph, not from the solve: a cycle left only with
    a probability below the double's resolution next to 1 (a branch of 1e-300 beside one of
    1 - 1e-300, stored as 1.0) makes ``I - P`` singular in floating point, and the solve then
    returns any value for it (0 was seen) although the chain leaves the cycle almost surely."""
    allowed = ~avoid & ~target
    can = can_reach(P, target, allowed)  # the rest: probability 0
    surely = ~can_reach(P, ~can, allowed)  # no path to a probability-0 state: probability 1
    x = np.zeros(P.shape[0])
    x[surely] = 1.0
    maybe = can & ~surely
    if maybe.any():
        A = sp.identity(int(maybe.sum()), format="csc") - P[maybe][:, maybe].tocsc()
        b = np.asarray(P[maybe][:, surely].sum(axis=1)).ravel()
        x[maybe] = spla.spsolve(A, b) if A.shape[0] > 1 else b / A.toarray()[0, 0]
    return x


def expected_reward(P: sp.csr_matrix, reward: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Expected total reward until ``target`` (infinite where the target is not reached almost surely)."""
    n = P.shape[0]
    unsure = ~almost_surely_reaching(P, target)  # P(reach) < 1: an infinite expected reward
    e = np.zeros(n)
    e[unsure] = np.inf
    solve = ~target & ~unsure
    if solve.any():
        A = sp.identity(int(solve.sum()), format="csc") - P[solve][:, solve].tocsc()
        b = reward[solve]
        e[solve] = spla.spsolve(A, b) if A.shape[0] > 1 else b / A.toarray()[0, 0]
    return e
