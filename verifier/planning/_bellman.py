"""The certificate of optimality of the min-cost and the min-unsafe problems on a stopping model:
a lower bound L of the optimum V* with L <= T(L), checked in floating point with the rounding
counted (twinguard.verifier.planning.policy_iteration explains why that bounds V*).

The candidate. For a policy with values x and expected steps t, every row a of a state s has a
shortfall need(a) = x(s) - (r(a) + P(a) x): positive where a is better than the policy's own row.
The improvement still available from s is D = n + P_policy D, n(s) = the largest shortfall at s
(0 where the policy is greedy): the policy's own accumulation of it, one more substitution on its
chain. Then L = max(0, x - D - d t), d covering what D does not (a row whose successors accumulate
more of it than the policy's), so that the lower bound at the current state is lowered only by the
improvements ahead of it -- a policy left one improvement short (rolling policy iteration) keeps a
tight bound.

The check needs no product with L: the stored L_j >= x_j - D_j - d t_j - 2 eps (x_j + D_j + d t_j)
(its rounding), so in exact arithmetic r + P L >= (1 - 2 eps)(r + P x) - (1 + 2 eps) P D - d (1 +
2 eps) P t at every row; the computed r + P x, P D and P t bound those within their rows' gamma
(``Ahead.below`` / ``Ahead.above``, which also cover the rounding of the few operations here).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ._ahead import Ahead

TINY = np.finfo(float).tiny  # more than all underflowed products of a row together


def certify_optimum(ahead: Ahead, P: sp.csr_matrix, pv, j: int, Q: np.ndarray) -> np.ndarray | None:
    """L with L <= T(L) for column ``j`` of the policy values ``pv`` (module docstring), or None
    where the candidate fails the check. ``Q`` = r + P x at every row, as computed."""
    x, t = pv.x[j], np.maximum(pv.x[2], 1.0)
    low = Q * ahead.below
    low -= TINY  # <= (1 - 2 eps) (r + P x), exactly
    xs = x[ahead.state_of]
    need = xs - low
    shortfall = np.maximum.reduceat(need, ahead.starts)
    # a genuine shortfall only (a better row within the tie tolerance); rounding is left to d
    shortfall[(shortfall <= 16.0 * ahead.gamma_max * x) | (x <= 0.0)] = 0.0
    if np.any(shortfall > 0.0):
        D = pv.system.accumulate(P, shortfall)
        if D is None:
            return None
        np.maximum(D, 0.0, out=D)
        PD = P @ D
        PD *= ahead.above
        PD += TINY  # >= (1 + 2 eps) P D, exactly
    else:
        D, PD = np.zeros_like(x), np.zeros_like(Q)
    high = P @ t
    high *= ahead.above
    high += TINY  # >= (1 + 2 eps) P t, exactly
    base = low - PD  # <= r + P (x - D), exactly, as far as x and D go
    rest = need - D[ahead.state_of] + PD  # what D leaves to d: rows whose successors accumulate more
    slope = t[ahead.state_of] - high
    short = (rest > 0.0) & (xs > 0.0)
    rest, slope = rest[short], slope[short]
    if np.any(slope <= 0.0):
        return None  # such a row does not move towards the end: no d covers it
    d = float(np.max(rest / slope, initial=0.0))
    for factor in (1.0 + 1e-6, 2.0, 10.0):
        dd = d * factor + TINY
        lower = x - D
        lower -= dd * t
        np.maximum(lower, 0.0, out=lower)
        best = np.minimum.reduceat(base - dd * high, ahead.starts)  # <= T(L) at every state, exactly
        if np.all((lower <= best) | (lower == 0.0)):
            return lower
    return None
