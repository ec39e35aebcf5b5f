"""Sound bounds of a Markov chain's expected reward (and of any fixed point of b + A x with A
transient, such as expected numbers of visits: :func:`fixed_point_bounds`) by an inductive
certificate, in plain numpy.

For the states M that reach the target almost surely and are not targets, the expected reward x*
is the unique fixed point of F(x) = b + A x (A: the chain restricted to M, transient; b: the
reward collected in M). F is monotone and its iterates from any start converge to x*, so

* U with F(U) <= U is an upper bound (x* = lim F^n(U) <= U), and
* L >= 0 with F(L) >= L is a lower bound.

Both candidates come from an approximate solution x and the expected number of steps t before M is
left: U = x + d t, L = max(0, x - d t), with d the residual of x over 1 minus the residual of t.
Each inequality is checked in floating point with the rounding error of the products added against
it, so a bound that passes is a bound of the exact x*. Nothing here is taken from the solver that
produced x: it only has to be close enough for the check to pass.
"""

from __future__ import annotations

import sys

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from .graph import almost_surely_reaching

EPS = sys.float_info.epsilon


def _apply_up(A: sp.csr_matrix, b: np.ndarray, v: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """An upper bound of the exact b + A v (v >= 0): the float result plus its rounding error."""
    f = b + A @ v
    return f + gamma * (b + A @ np.abs(v)) + np.finfo(float).tiny


def _apply_down(A: sp.csr_matrix, b: np.ndarray, v: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    f = b + A @ v
    return f - gamma * (b + A @ np.abs(v)) - np.finfo(float).tiny  # tiny: an underflowed product


def expected_reward_bounds(
    P: sp.csr_matrix, reward: np.ndarray, target: np.ndarray, at: int
) -> tuple[float, float, float] | None:
    """(value, lower, upper) of the expected reward collected before reaching ``target`` from state
    ``at`` of the chain ``P`` (S x S, rows summing to 1; ``reward``: float64[S], >= 0, collected on
    leaving a state), certified as above; None when no certificate passes (the caller keeps its
    refusal). A state reaching the target with probability below 1 has value infinity, exactly
    (a graph fact)."""
    n = P.shape[0]
    if target[at]:
        return 0.0, 0.0, 0.0
    sure = almost_surely_reaching(P, target)
    if not sure[at]:
        return float("inf"), float("inf"), float("inf")
    maybe = sure & ~target
    idx = np.flatnonzero(maybe)
    pos = np.full(n, -1, dtype=np.int64)
    pos[idx] = np.arange(idx.size)
    A = sp.csr_matrix(P[idx][:, idx])
    b = np.asarray(reward, dtype=np.float64)[idx]
    got = fixed_point_bounds(A, b)
    if got is None:
        return None
    x, lower, upper = got
    i = int(pos[at])
    return float(x[i]), float(lower[i]), float(upper[i])


def fixed_point_bounds(
    A: sp.csr_matrix,
    b: np.ndarray,
    entry_error: float = 0.0,
    solution: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(value, lower, upper) per entry of the least fixed point x* of F(x) = b + A x, certified as in
    the module docstring; None when no certificate passes. ``A`` >= 0 must be transient (A^n -> 0:
    a chain restricted to states that leave it almost surely, or its transpose) and ``b`` >= 0, so
    that x* is the only fixed point. With A a chain's transient part and b = e_s (1 at state s),
    the transpose gives the expected number of visits of every state from s. ``entry_error``: a
    relative error of A's entries themselves (A rounded from exact values), allowed for in every
    check like the products' own rounding. ``solution``: the caller's own approximations of x* and
    of the expected steps t (solved by a faster method for its structure) instead of the sparse LU
    solves here; they are checked like those."""
    A = sp.csr_matrix(A)
    b = np.asarray(b, dtype=np.float64)
    if np.any(b < 0) or not np.all(np.isfinite(b)):
        return None
    m = b.size
    if solution is None:
        I_A = (sp.identity(m, format="csc") - A).tocsc()
        solution = np.atleast_1d(spsolve(I_A, b)), np.atleast_1d(spsolve(I_A, np.ones(m)))
    x = np.maximum(np.asarray(solution[0], dtype=np.float64), 0.0)
    t = np.maximum(np.asarray(solution[1], dtype=np.float64), 1.0)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(t))):
        return None
    row_len = np.diff(A.indptr).astype(np.float64)
    gamma = (row_len + 2.0) * EPS * 1.01 + 2.0 * entry_error
    ones = np.ones(m)
    res_t = float(np.max(_apply_up(A, ones, t, gamma) - t))  # F_t(t) - t, F_t(v) = 1 + A v
    if not res_t < 0.5:  # t too far from the expected steps to bound anything
        return None
    for slack in (1e-12, 1e-9, 1e-6):
        res = max(float(np.max(_apply_up(A, b, x, gamma) - x)), 0.0)
        d = (res + slack * max(1.0, float(np.max(x)))) / (1.0 - res_t) * (1.0 + slack)
        upper = x + d * t
        if not np.all(_apply_up(A, b, upper, gamma) <= upper):
            continue
        res_lo = max(float(np.max(x - _apply_down(A, b, x, gamma))), 0.0)
        d_lo = (res_lo + slack * max(1.0, float(np.max(x)))) / (1.0 - res_t) * (1.0 + slack)
        lower = np.maximum(x - d_lo * t, 0.0)
        # where lower is 0 the exact F(lower) >= 0 holds anyway (b, A, lower >= 0)
        if not np.all((lower == 0.0) | (_apply_down(A, b, lower, gamma) >= lower)):
            continue
        return x, lower, upper
    return None
