"""Values of a finite Markov chain solved here, with no Storm code and none of twinguard's solvers:
the reachability probability P[avoid-free path to target] and the expected total reward until a
target, each with bounds that enclose the exact value of the chain as given.

A chain is a list of rows ``{successor: probability}`` (exact :class:`~fractions.Fraction` s);
a state whose value is fixed (a target, a state to avoid) may have an empty row. Two solvers:

* ``exact`` -- the graph analysis first (states of probability 0, of infinite reward), then the
  linear system solved in exact rational arithmetic, strongly connected component by component
  (sinks first, so every later component's values are known numbers), each component by sparse
  Gaussian elimination. The bounds are the exact value rounded down and up to doubles.
* ``float`` -- the same graph analysis, then a scipy sparse LU solve ``(I - Q) x = b`` and a
  rigorous bound of its error from the residual: for the M-matrix ``A = I - Q`` (its inverse is
  non-negative), a vector ``y >= 0`` with ``A y >= c > 0`` (the expected number of steps, solved
  for and checked with its rounding accounted for) gives ``|x - x~| <= max|r| * y / c``, where
  ``r = b - A x~`` is bounded with the rounding of its own computation.

``auto`` takes ``exact`` for chains of at most :data:`EXACT_STATES` states whose components have at
most :data:`EXACT_COMPONENT` states, ``float`` otherwise."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.tolerances import BOUND_INFLATION

Row = dict[int, Fraction]
METHODS = ("auto", "exact", "float")
EXACT_STATES = 20_000  # ``auto``: at most this many states for the exact solve
EXACT_COMPONENT = 300  # ... and no strongly connected component larger than this
_UNIT = 2.0**-53  # the unit roundoff of a double


@dataclass(frozen=True)
class Solution:
    """A chain's value at one state: sound bounds, the exact value when the exact solver ran (None
    for an infinite value or the float solver), and which solver it was."""

    bounds: Bounds
    exact: Fraction | None
    method: str


def _rounded(x: Fraction) -> Bounds:
    """The exact value as a double, with the neighbouring doubles that enclose it."""
    v = float(x)
    lo = v if Fraction(v) <= x else math.nextafter(v, -math.inf)
    hi = v if Fraction(v) >= x else math.nextafter(v, math.inf)
    return Bounds(v, lo, hi)


def _backward(rows: Sequence[Row], seeds: set[int], through: set[int]) -> set[int]:
    """The seeds and the states of ``through`` with a positive-probability path into them."""
    preds: list[list[int]] = [[] for _ in rows]
    for s, row in enumerate(rows):
        if s in through:
            for t, p in row.items():
                if p:
                    preds[t].append(s)
    found, stack = set(seeds), list(seeds)
    while stack:
        for s in preds[stack.pop()]:
            if s not in found:
                found.add(s)
                stack.append(s)
    return found


def _components(rows: Sequence[Row], unknown: list[int]) -> list[list[int]]:
    """The strongly connected components of the chain restricted to ``unknown``, sinks first
    (Tarjan's algorithm, iterative)."""
    inside = set(unknown)
    index: dict[int, int] = {}
    low: dict[int, int] = {}
    on_stack: set[int] = set()
    stack: list[int] = []
    out: list[list[int]] = []
    for root in unknown:
        if root in index:
            continue
        work = [(root, iter([t for t, p in rows[root].items() if p and t in inside]))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            s, succ = work[-1]
            nxt = next(succ, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = len(index)
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter([t for t, p in rows[nxt].items() if p and t in inside])))
                elif nxt in on_stack:
                    low[s] = min(low[s], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[s])
            if low[s] == index[s]:
                comp = []
                while True:
                    t = stack.pop()
                    on_stack.discard(t)
                    comp.append(t)
                    if t == s:
                        break
                out.append(comp)
    return out


def _eliminate(equations: dict[int, tuple[Row, Fraction]]) -> dict[int, Fraction]:
    """Solve ``x_s = sum_t a_st x_t + c_s`` (t among the equations' own states) exactly, by sparse
    Gaussian elimination: each state in turn is expressed through the states not yet eliminated,
    then the values come back in reverse order."""
    eqs = {s: (dict(a), c) for s, (a, c) in equations.items()}
    users: dict[int, set[int]] = {s: set() for s in eqs}
    for s, (a, _) in eqs.items():
        for t in a:
            users[t].add(s)
    order: list[int] = []
    for k in list(eqs):
        a, c = eqs[k]
        loop = a.pop(k, Fraction(0))
        users[k].discard(k)
        if loop:  # x_k = loop x_k + rest  =>  x_k = rest / (1 - loop); 1 - loop > 0 on a transient state
            scale = 1 / (1 - loop)
            a = {t: p * scale for t, p in a.items()}
            c *= scale
            eqs[k] = (a, c)
        for s in users.pop(k):
            sa, sc = eqs[s]
            w = sa.pop(k)
            for t, p in a.items():
                sa[t] = sa.get(t, Fraction(0)) + w * p
                users[t].add(s)
            eqs[s] = (sa, sc + w * c)
        for t in a:
            users[t].discard(k)
        order.append(k)
    values: dict[int, Fraction] = {}
    for k in reversed(order):
        a, c = eqs[k]
        values[k] = c + sum((p * values[t] for t, p in a.items()), Fraction(0))
    return values


def _solve_exact(
    rows: Sequence[Row], fixed: dict[int, Fraction], rhs: dict[int, Fraction], start: int, components: list[list[int]]
) -> Fraction:
    """``x_s = rhs_s + sum_t P_st x_t`` on the states not ``fixed`` (their strongly connected
    ``components``, sinks first); the value at ``start``."""
    if start in fixed:
        return fixed[start]
    values = dict(fixed)
    for comp in components:
        members = set(comp)
        equations = {}
        for s in comp:
            a: Row = {}
            c = rhs.get(s, Fraction(0))
            for t, p in rows[s].items():
                if t in members:
                    a[t] = a.get(t, Fraction(0)) + p
                else:
                    c += p * values[t]
            equations[s] = (a, c)
        values.update(_eliminate(equations))
    return values[start]


def _gamma(k: np.ndarray) -> np.ndarray:
    """A generous bound of the relative rounding error of a sum of k products in doubles."""
    n = 2.0 * (k + 4.0)
    return n * _UNIT / (1.0 - n * _UNIT)


def _solve_float(rows: Sequence[Row], fixed: dict[int, Fraction], rhs: dict[int, Fraction], start: int) -> Bounds:
    """The float solve with its rigorous error bound (module docstring)."""
    if start in fixed:
        return _rounded(fixed[start])
    unknown = [s for s in range(len(rows)) if s not in fixed]
    pos = {s: i for i, s in enumerate(unknown)}
    n = len(unknown)
    r_, c_, v_ = [], [], []
    b = np.zeros(n)
    for s in unknown:
        acc = float(rhs.get(s, 0))
        for t, p in rows[s].items():
            if t in pos:
                r_.append(pos[s])
                c_.append(pos[t])
                v_.append(float(p))
            else:
                acc += float(p) * float(fixed[t])
        b[pos[s]] = acc
    Q = sp.csr_matrix((v_, (r_, c_)), shape=(n, n))
    A = (sp.identity(n, format="csr") - Q).tocsc()
    lu = spla.splu(A)
    x, y = lu.solve(b), lu.solve(np.ones(n))
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y)) and np.all(y >= 0)):
        raise ArithmeticError("the float solve of the chain broke down")
    k = np.diff(Q.indptr).astype(float) + np.array([len(rows[s]) for s in unknown], float)
    g = _gamma(k)
    # A y >= c, the rounding of computing A y subtracted
    ay = y - Q @ y
    c = float(np.min(ay - g * (y + Q @ y)))
    if not c > 0:
        raise ArithmeticError("the chain is too ill-conditioned for the float error bound")
    # |b - A x~| with the rounding of b's and the residual's own computation added
    ax = np.abs(x)
    rho = float(np.max(np.abs(b - (x - Q @ x)) + 2 * g * (np.abs(b) + ax + Q @ ax))) if n else 0.0
    err = rho * y[pos[start]] / c * (1.0 + BOUND_INFLATION) + 2 * _UNIT * abs(x[pos[start]])
    v = float(x[pos[start]])
    return Bounds(v, math.nextafter(v - err, -math.inf), math.nextafter(v + err, math.inf))


def _solution(
    rows: Sequence[Row],
    fixed: dict[int, Fraction],
    rhs: dict[int, Fraction],
    start: int,
    method: str,
    probability: bool,
) -> Solution:
    """The solve ``method`` names (``auto``: the module docstring's rule)."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if method != "float" and (method == "exact" or len(rows) <= EXACT_STATES):
        components = _components(rows, [s for s in range(len(rows)) if s not in fixed])
        if method == "exact" or all(len(c) <= EXACT_COMPONENT for c in components):
            x = _solve_exact(rows, fixed, rhs, start, components)
            return Solution(_rounded(x), x, "exact")
    b = _solve_float(rows, fixed, rhs, start)
    if probability:
        b = Bounds(min(max(b.value, 0.0), 1.0), max(b.lower, 0.0), min(b.upper, 1.0))
    return Solution(b, None, "float")


def reach_probability(
    rows: Sequence[Row], target: set[int], avoid: set[int], start: int, *, method: str = "auto"
) -> Solution:
    """P[ !avoid U target ] from ``start`` (a target state counts as reached even if it is also
    to be avoided)."""
    avoid = avoid - target
    others = set(range(len(rows))) - target - avoid
    maybe = _backward(rows, target, others) - target  # a path to the target avoiding ``avoid``
    zero = others - maybe | avoid
    sure = maybe - _backward(rows, zero, maybe)  # no path to a state of probability 0: exactly 1
    fixed = {s: Fraction(0) for s in range(len(rows)) if s not in maybe}
    fixed.update({s: Fraction(1) for s in target | sure})
    return _solution(rows, fixed, {}, start, method, probability=True)


def expected_reward(
    rows: Sequence[Row], reward: Sequence[Fraction], target: set[int], start: int, *, method: str = "auto"
) -> Solution:
    """The expected total reward collected until ``target`` (rewards of target states not counted),
    infinite where the target is reached with probability less than one."""
    states = set(range(len(rows)))
    doomed = states - _backward(rows, target, states - target)  # cannot reach the target at all
    unsure = _backward(rows, doomed, states - target) - target if doomed else set()
    if start in unsure:
        return Solution(Bounds(math.inf, math.inf, math.inf), None, "graph analysis")
    fixed = {s: Fraction(0) for s in target}
    fixed.update({s: Fraction(0) for s in unsure})  # never reached from a state of finite value
    rhs = {s: Fraction(reward[s]) for s in states - set(fixed)}
    return _solution(rows, fixed, rhs, start, method, probability=False)
