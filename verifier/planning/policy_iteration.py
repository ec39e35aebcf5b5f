"""Certified policy iteration on the states ahead: a policy's values with rigorous bounds, and the
optimum of a stopping model without Storm.

The problems. On the states ahead (:mod:`._ahead`), with a non-negative reward per row -- its
expected cost (``cost``), or its one-step probability of entering a crash state that is not a goal
(``unsafe``) -- the optimum is the least expected total reward V* collected before a done state,
the fixed point of the Bellman operator

    T(V)(s) = min over the rows a of s of  r(a) + sum_j P(a, j) V(j)      (V = 0 at done states).

On a stopping model (every scheduler reaches goal or crash almost surely) the unsafe optimum is
1 - the best achievable safety, and a policy's safety is 1 - its unsafe value.

A policy's values (:func:`evaluate`). One solve of the policy's chain on all states ahead (a
substitution when the policy is acyclic) for three right-hand sides: the cost, the unsafe
probability and 1 (the expected number of steps t). The error of each column x is bounded by its
residual: |x* - x| <= (I - P)^-1 |b + P x - x| <= max|residual| t*, with t* <= t / (1 - rho) (rho:
the residual of t), the residuals computed with their own rounding counted. The bounds also allow
for the affine instantiation's entries differing from Storm's by up to 4 units in the last place
(:class:`.affine.AffineModel` checks that): 4 (k + 2) eps max|x| t* more, k the longest row. A state
from which the policy cannot reach a crash (zero unsafe reward on a set closed under the policy's
successors, a graph fact checked exactly) is safe with probability exactly 1.

The iteration (:func:`iterate`). From a given policy (the previous estimate's: between two
estimates the optimal policy changes in few states): evaluate it, then let every state take the
first of its rows whose value r + P x is within the tie tolerance :data:`POLICY_TIE` (relative) of
the state's best, until the policy repeats. A state thus leaves its row for a row better by more
than the tolerance, or for the first of rows tied within it. A policy seen before ends the
iteration without a result (no cycling among tied policies), as does :data:`MAX_ROUNDS`. The result
depends on the start only through ties; the engine starts every mission's first solve the same way
and chains the rest, so that a mission's solves are a function of its own steps.

The certificate of optimality (:func:`certify_optimum`). A lower bound L = max(0, x - d t) of the
optimum, d the least margin that covers the Bellman residual of x (every row, rounding included),
checked to satisfy L <= T(L) in floating point with every row's rounding counted against it
(Higham's gamma; all terms are non-negative). On a **stopping** model every policy is proper, so T
is a contraction in a weighted maximum norm and T^k(L) -> V* from any L; T is monotone, so
L <= T(L) <= T^2(L) <= ... <= V*. On a model that does not stop an improper policy has an infinite
value and T^k need not converge: the caller must not use this module there. The upper bound of the
optimum is the final policy's own (:func:`evaluate`). No result, or a check that fails, leaves the
caller with Storm's sound engine.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.tolerances import BOUND_INFLATION, POLICY_TIE

from ._ahead import EPS, Ahead, System
from ._bellman import certify_optimum

MAX_ROUNDS = 60  # policy evaluations per solve; a warm start needs one to three
TINY = np.finfo(float).tiny  # more than all underflowed products of a row together
COLUMNS = {"cost": 0, "unsafe": 1}


@dataclass
class PolicyValues:
    """A deterministic policy's values on the states ahead at one estimate, with error bounds."""

    system: System
    x: np.ndarray  # float64[3, n]: cost, unsafe probability, expected steps (approximate)
    err: np.ndarray  # float64[2]: per step of t*, the error bound of the cost and unsafe columns
    stretch: float  # t* <= t * stretch
    reward_unsafe: np.ndarray  # float64[n]: the policy's one-step unsafe probabilities
    _zero: np.ndarray | None = None  # bool[n]: the policy cannot crash from there (a graph fact)

    @property
    def sel(self) -> np.ndarray:
        return self.system.sel

    def _bounds(self, i: int, j: int) -> tuple[float, float, float]:
        v = float(self.x[j, i])
        e = float(self.err[j]) * max(float(self.x[2, i]), 1.0) * self.stretch * (1.0 + BOUND_INFLATION)
        return v, math.nextafter(max(0.0, v - e), -math.inf), math.nextafter(v + e, math.inf)

    def cost_at(self, state: int) -> Bounds:
        v, lo, hi = self._bounds(int(self.system.ahead.pos[state]), 0)
        lo = max(0.0, lo)
        return Bounds(min(max(v, lo), hi), lo, hi)

    def safety_at(self, state: int) -> Bounds:
        i = int(self.system.ahead.pos[state])
        if self.x[1, i] == 0.0 and self.never_crashes()[i]:
            return Bounds.exact(1.0)
        u, lo, hi = self._bounds(i, 1)
        lower = max(0.0, math.nextafter(1.0 - hi, -math.inf))
        upper = min(1.0, math.nextafter(1.0 - max(0.0, lo), math.inf))
        return Bounds(min(max(1.0 - u, lower), upper), lower, upper)

    def never_crashes(self) -> np.ndarray:
        """bool[n]: the states whose unsafe value is exactly 0 (computed on first use)."""
        if self._zero is None:
            self._zero = _never_crashes(self.system.matrix_pattern(), self.reward_unsafe, self.x[1])
        return self._zero

    def steps_at(self, state: int) -> float:
        return float(self.x[2, int(self.system.ahead.pos[state])])


def evaluate(
    ahead: Ahead,
    P: sp.csr_matrix,
    rewards: tuple[np.ndarray, np.ndarray],
    sel: np.ndarray,
    reuse_order: bool = False,
) -> PolicyValues | None:
    """The values of the policy choosing local row ``sel[i]`` at state i, with their error bounds
    (module docstring); None where the system cannot be solved or its steps do not settle.
    ``reuse_order``: :meth:`Ahead.system`'s."""
    system = ahead.system(sel, reuse_order)
    n = ahead.n
    B = np.empty((3, n))
    B[0], B[1], B[2] = rewards[0][sel], rewards[1][sel], 1.0
    solved = system.solve(P, B)
    if solved is None:
        return None
    X, res = solved
    rho = float(res[2])
    if not rho < 0.5:
        return None
    np.maximum(X, 0.0, out=X)  # every exact value is >= 0: clipping only moves towards it
    k = float(ahead.longest)
    model = 4.0 * (k + 2.0) * EPS * np.max(X[:2], axis=1)  # the instantiation's last bits, per step
    err = np.asarray(res[:2] + TINY + model, dtype=np.float64)
    return PolicyValues(system=system, x=X, err=err, stretch=1.0 / (1.0 - rho), reward_unsafe=B[1])


def _never_crashes(pattern: sp.csr_matrix, reward: np.ndarray, unsafe: np.ndarray) -> np.ndarray:
    """The states whose unsafe value is exactly 0: the largest set of states with zero reward whose
    every successor under the policy lies in it (so no crash is reachable); found from the states
    whose computed value is 0, which contain it."""
    zero = (unsafe == 0.0) & (reward == 0.0)
    for _ in range(pattern.shape[0] + 1):
        leaks = pattern @ (~zero).astype(np.float64)
        keep = zero & (leaks == 0.0)
        if np.array_equal(keep, zero):
            return zero
        zero = keep
    return zero


def improved(ahead: Ahead, Q: np.ndarray, sel: np.ndarray, tie: float = POLICY_TIE) -> np.ndarray:
    """Policy improvement with ties: each state keeps its row unless another is better than it by
    more than ``tie`` (relative to the state's best; :data:`POLICY_TIE`); then it takes the first
    row within that tolerance of its best."""
    best = np.minimum.reduceat(Q, ahead.starts)
    slack = best + tie * np.abs(best)
    keep = Q[sel] <= slack
    if keep.all():
        return sel
    tied = Q <= slack[ahead.state_of]
    first = np.minimum.reduceat(np.where(tied, np.arange(ahead.m), ahead.m), ahead.starts)
    return np.where(keep, sel, first)


def local_rows(ahead: Ahead, rows: np.ndarray) -> np.ndarray:
    """The local rows of a policy given as a global row per state (restricted to the states ahead)."""
    return ahead.starts + (np.asarray(rows, dtype=np.int64)[ahead.states] - ahead.am.groups[ahead.states])


@dataclass
class Optimum:
    """The result of :func:`iterate`: the last policy evaluated with its values and the certified
    lower bound of the optimum."""

    values: PolicyValues
    lower: np.ndarray  # float64[n]: L with L <= T(L), checked: a lower bound of the optimum
    rounds: int  # policy evaluations
    kind: str = "cost"

    def lower_at(self, state: int) -> float:
        """The certified lower bound at ``state``, less the instantiation's allowance (as the upper
        bounds carry it)."""
        pv = self.values
        i = int(pv.system.ahead.pos[state])
        j = COLUMNS[self.kind]
        slack = 4.0 * (pv.system.ahead.longest + 2.0) * EPS * float(np.max(pv.x[j])) * max(float(pv.x[2, i]), 1.0)
        return max(0.0, math.nextafter(float(self.lower[i]) - slack * pv.stretch, -math.inf))


def iterate(
    ahead: Ahead,
    P: sp.csr_matrix,
    rewards: tuple[np.ndarray, np.ndarray],
    kind: str,
    start: np.ndarray,
    evaluated: Callable[[np.ndarray], PolicyValues | None] | None = None,
    rounds: int = MAX_ROUNDS,
) -> Optimum | None:
    """Policy iteration for ``kind`` (cost | unsafe) from the local policy ``start``, at most
    ``rounds`` evaluations, and the certificate of the last policy evaluated (module docstring);
    None where it gives none. ``evaluated(sel)``: the caller's cache of :func:`evaluate`."""
    j = COLUMNS[kind]
    r = rewards[j]
    value_of = evaluated or (lambda s: evaluate(ahead, P, rewards, s))
    sel = np.asarray(start, dtype=np.int64)
    seen: set[bytes] = set()
    for done in range(1, rounds + 1):
        pv = value_of(sel)
        if pv is None:
            return None
        Q = r + P @ pv.x[j]
        new = improved(ahead, Q, sel)
        if new is sel or done == rounds:
            lower = certify_optimum(ahead, P, pv, j, Q)
            return None if lower is None else Optimum(values=pv, lower=lower, rounds=done, kind=kind)
        seen.add(sel.tobytes())
        if new.tobytes() in seen:  # a cycle among tied policies: no result (Storm decides)
            return None
        sel = new
    return None
