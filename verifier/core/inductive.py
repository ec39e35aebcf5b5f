"""Sound bounds of a Markov chain's expected reward by an inductive certificate, in plain numpy.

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
    if np.any(b < 0) or not np.all(np.isfinite(b)):
        return None
    m = idx.size
    I_A = (sp.identity(m, format="csc") - A).tocsc()
    x = np.maximum(spsolve(I_A, b), 0.0)
    t = np.maximum(spsolve(I_A, np.ones(m)), 1.0)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(t))):
        return None
    row_len = np.diff(A.indptr).astype(np.float64)
    gamma = (row_len + 2.0) * EPS * 1.01
    ones = np.ones(m)
    res_t = float(np.max(_apply_up(A, ones, t, gamma) - t))  # F_t(t) - t, F_t(v) = 1 + A v
    if not res_t < 0.5:  # t too far from the expected steps to bound anything
        return None
    i = int(pos[at])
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
        return float(x[i]), float(lower[i]), float(upper[i])
    return None
