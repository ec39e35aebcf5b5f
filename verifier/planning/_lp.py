"""The occupation-measure LP of constrained planning, solved with HiGHS (scipy): the independent
check of the constrained optimum on models small enough for it."""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from twinguard.verifier.core.errors import CertificateError

from ._policy import PolicyModel

LP_MAX_CHOICES = 20000  # HiGHS took 2.4 s at 1.4e4 choices, 31 s at 3.5e4, > 150 s at 1e5 (benchmarks/constrained.py)


def solve_lp(
    pm: PolicyModel, p: float, fallback: np.ndarray, time_limit: float | None = None
) -> tuple[float, np.ndarray, float] | None:
    """min expected cost s.t. P(reach goal) >= p over occupation measures: (value, policy, seconds),
    the policy taking ``fallback``'s distribution where the measure is (next to) zero; None if
    infeasible; TimeoutError past ``time_limit``."""
    live = pm.transient[pm.state_of]
    rows = np.flatnonzero(live)
    Tl, sl = pm.T[rows], pm.state_of[rows]
    t = np.flatnonzero(pm.transient)
    pos = np.full(pm.S, -1)
    pos[t] = np.arange(len(t))
    out_flow = sp.csr_matrix((np.ones(len(rows)), (pos[sl], np.arange(len(rows)))), shape=(len(t), len(rows)))
    A_eq = (out_flow - Tl[:, t].T).tocsr()
    b_eq = (t == pm.init).astype(float)
    p_goal = np.asarray(Tl[:, np.flatnonzero(pm.goal)].sum(axis=1)).ravel()
    from scipy.optimize import linprog  # here: scipy.optimize is a fifth of a second to import

    t0 = time.perf_counter()
    res = linprog(
        pm.cost[rows],
        A_ub=-p_goal[None, :],
        b_ub=[-p],
        A_eq=A_eq,
        b_eq=b_eq,
        bounds=(0, None),
        method="highs",
        options={"time_limit": time_limit} if time_limit else None,
    )
    seconds = time.perf_counter() - t0
    if res.status == 2:
        return None
    if res.status == 1:
        raise TimeoutError(f"HiGHS stopped at its limit after {seconds:.1f} s: {res.message}")
    x, value = res.x, res.fun
    if res.status != 0 or x is None or value is None:
        raise CertificateError(f"the constrained LP did not solve: {res.message}")
    y = np.zeros(pm.R)
    y[rows] = np.maximum(x, 0.0)
    return float(value), pm.of_occupation(y, fallback, floor=1e-300), seconds
