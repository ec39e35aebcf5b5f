"""Robust value iteration over a box of parameters, on the affine arrays (twinguard.verifier.planning.affine).

Semantics. Nature may choose q anywhere in the box B, independently at every state (the
(s, a)-rectangular relaxation that parameter lifting uses too). The true q is one fixed point of B,
which is one of nature's choices, so for every scheduler the robust value is a sound *lower* bound
of min over q in B of its safety, and a sound *upper* bound of max over q in B of its expected cost.

Per row, every entry is ``const + coef * q[param]`` and the row's reward ``c0 + c1 * q[param]``, so
a row's value under V is affine in q: ``base(V) + sum_k g_k(V) q_k``; nature's best reply is a
corner per row (q_k = lo_k where g_k >= 0 when it minimises). A randomised policy's state value is
the mix of its rows' affine forms, and nature answers the mix. A model with multilinear entries
(``q_a*(1 - q_b)``: affine.py's polynomial entries) adds products of parameters,
``+ sum_mu h_mu(V) prod_{k in mu} q_k``; the row value is then multilinear in q, its extremes over
the box lie at corners, and nature's reply is the best of the box's 2^n corners.

Soundness of the numbers. The iteration from below (0, goal = 1) gives k-step values, each a lower
bound. An upper bound is obtained by the inductive check of optimistic value iteration: a vector U
with F(U) <= U bounds the fixpoint from above when the game stops (every scheduler ends in goal or
crash almost surely whatever nature does -- a graph property, the same for every q strictly inside
(0, 1), checked by the caller). Both are widened by the rounding estimate of the sums involved.

On the states ahead. Given a structure restricted to the states ahead of a current state
(:meth:`Structure.restricted`), the iteration sweeps those states' levels only: their values are
those of the whole model's iteration (the states ahead reach only themselves and done states, whose
values are fixed), the other states keep their start (0, and 1 / infinity above) and their rows the
first of their state; no number there may be used.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from twinguard.verifier.core.bounds import Bounds

from ._robust_box import Box
from ._robust_levels import Level, Rows, Structure, _terms
from .affine import AffineModel

__all__ = ["Level", "Robust", "RobustArrays", "Rows", "Structure", "_terms", "deterministic"]

EPS = sys.float_info.epsilon
MAX_ITERATIONS = 200_000


@dataclass
class Robust:
    """Per state: sound lower and upper bounds of the robust value; the chosen row per state."""

    lower: np.ndarray
    upper: np.ndarray
    rows: np.ndarray | None  # the scheduler's global row per state (None: a given policy)
    iterations: int

    def at(self, s: int) -> Bounds:
        lo, hi = float(self.lower[s]), float(self.upper[s])
        return Bounds(lo, lo, hi)


class RobustArrays:
    """The affine model's entries split per parameter, and the box's endpoints."""

    def __init__(self, am: AffineModel, box: Box, structure: Structure | None = None):
        self.structure = structure if structure is not None and structure.am is am else Structure(am)
        if sorted(box.names) != sorted(am.parameters):
            raise ValueError(f"the box bounds {box.names}, the model has {am.parameters}")
        self.am = am
        R, S = len(am.indptr) - 1, am.n_states
        self.R, self.S = R, S
        self.lo = np.array([box.lo(n) for n in am.parameters])
        self.hi = np.array([box.hi(n) for n in am.parameters])
        split = self.structure.split()
        whole = split.whole
        # products of two or more parameters (multilinear entries): their index sets and matrices
        self.products, self.H = split.products, whole.H
        # the box's corners, where a multilinear entry takes its extremes (none without products)
        self.corners = _corners(self.lo, self.hi) if self.H else np.zeros((0, len(am.parameters)))
        self.goal = am.goal.copy()
        self.stop = am.done
        row_len = np.diff(am.indptr)
        terms = max((len(f.terms) for f in am.functions), default=1)
        self.rel = 4.0 * (float(row_len.mean() if R else 1.0) * terms + 2.0) * S * EPS

    # -- the operator --------------------------------------------------------------------------

    def _affine(
        self, V: np.ndarray, with_cost: bool, part: Rows | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        p = self.structure.split().whole if part is None else part
        base = p.const @ V
        G = np.stack([C @ V for C in p.coef], axis=1) if p.coef else np.zeros((p.const.shape[0], 0))
        if with_cost:
            base = base + p.cost0
            G = G + np.stack(p.cost1, axis=1) if p.cost1 else G
        Hv = np.stack([H @ V for H in p.H], axis=1) if p.H else None
        return base, G, Hv

    def _nature(self, base: np.ndarray, G: np.ndarray, minimise: bool, Hv: np.ndarray | None = None) -> np.ndarray:
        if Hv is None:
            low_wins = (G >= 0) if minimise else (G < 0)
            q = np.where(low_wins, self.lo, self.hi)
            return base + (G * q).sum(axis=1)
        return _at_corners(base, G, Hv, self.corners, self.products, minimise)

    def row_values(self, V: np.ndarray, objective: str, part: Rows | None = None) -> np.ndarray:
        """Each row's value under V with nature's worst reply (min for safety, max for cost); of
        the rows of ``part`` (default: every row)."""
        base, G, Hv = self._affine(V, objective == "cost", part)
        return self._nature(base, G, minimise=objective == "safety", Hv=Hv)

    def _fix(self, V: np.ndarray, objective: str) -> np.ndarray:
        if objective == "safety":
            return np.where(self.stop, self.goal.astype(float), V)
        return np.where(self.stop, 0.0, V)

    def _best(self, rv: np.ndarray, objective: str, allowed: np.ndarray | None) -> np.ndarray:
        g = self.am.groups
        if allowed is not None:
            rv = np.where(allowed, rv, -np.inf if objective == "safety" else np.inf)
        red = np.maximum if objective == "safety" else np.minimum
        nonempty = np.diff(g) > 0
        out = np.zeros(self.S)
        out[nonempty] = red.reduceat(rv, g[:-1][nonempty])
        return out

    # -- iteration, level by level of the condensation (successors first) -----------------------

    def solve(
        self,
        objective: str,
        *,
        precision: float = 1e-6,
        allowed: np.ndarray | None = None,
        policy: np.ndarray | None = None,
        against: bool = True,
        seek_upper: bool = True,
    ) -> Robust:
        """The robust optimum (the scheduler maximises safety / minimises cost, nature opposes), or a
        given policy's robust value (``policy``: one probability per row). ``against=False``: nature
        helps instead (the best case over the box; only for a given policy). ``seek_upper=False``: a
        cost optimum wanted for its rows only (they come from the lower iterates): no upper bounds
        are sought, ``upper`` is infinite."""
        if not against and policy is None:
            raise ValueError("a favourable nature is defined for a given policy only")
        lo = self._fix(np.zeros(self.S), objective)
        hi = self._fix(np.full(self.S, 1.0 if objective == "safety" else np.inf), objective)
        total = 0
        for lev in self.structure.levels:
            total += self._level(lev, lo, hi, objective, precision, allowed, policy, against, seek_upper)
        lower = np.where(lo > 0, np.nextafter(lo - self.rel * np.abs(lo), -np.inf), 0.0)
        upper = np.nextafter(hi + self.rel * np.abs(hi), np.inf)
        if objective == "safety":
            lower, upper = np.clip(lower, 0.0, 1.0), np.clip(upper, 0.0, 1.0)
        upper = np.where(self.stop, hi, upper)
        lower = np.where(self.stop, lo, lower)
        rows = self._greedy(lo, objective, allowed) if policy is None else None
        return Robust(lower=lower, upper=upper, rows=rows, iterations=total)

    def _level(
        self,
        lev: Level,
        lo: np.ndarray,
        hi: np.ndarray,
        objective: str,
        precision: float,
        allowed,
        policy,
        against: bool = True,
        seek_upper: bool = True,
    ) -> int:
        """Solve one level's states in place (lower and upper bounds); the number of sweeps."""
        cost = objective == "cost"
        minimise = (objective == "safety") == against
        part = self.structure.split().level(lev)
        coef, hs = part.coef, part.H
        c0 = part.cost0 if cost else 0.0
        c1 = part.cost1 if cost else None
        if policy is not None:
            Pi = sp.csr_matrix(
                (np.asarray(policy, float)[lev.rows], np.arange(len(lev.rows)), lev.groups),
                shape=(len(lev.states), len(lev.rows)),
            )
        mask = None if allowed is None else allowed[lev.rows]
        red = np.minimum if cost else np.maximum
        worst = np.inf if cost else -np.inf

        stacked, n, k = part.stacked(), len(lev.rows), len(coef)
        C1 = np.stack(c1, axis=1) if cost and c1 else None

        def F(V: np.ndarray) -> np.ndarray:
            with np.errstate(invalid="ignore"):
                parts = stacked @ V
                base = parts[:n] + c0
                G = parts[n:].reshape(k, n).T
                if C1 is not None:
                    G = G + C1
                Hv = np.stack([H @ V for H in hs], axis=1) if hs else None
                if policy is not None:
                    base, G = Pi @ base, Pi @ G
                    Hv = Pi @ Hv if Hv is not None else None
                if Hv is None:
                    low_wins = (G >= 0) if minimise else (G < 0)
                    rv = base + (G * np.where(low_wins, self.lo, self.hi)).sum(axis=1)
                else:
                    rv = _at_corners(base, G, Hv, self.corners, self.products, minimise)
                rv = np.where(np.isnan(rv), np.inf, rv)
            if policy is not None:
                return rv
            if mask is not None:
                rv = np.where(mask, rv, worst)
            return red.reduceat(rv, lev.groups[:-1])

        st = lev.states
        if not lev.cyclic:  # successors are all in lower levels: one step is exact
            lo[st] = F(lo)
            hi[st] = F(hi) if seek_upper or not cost else np.inf
            return 1
        tol = precision * 1e-3
        sweeps = 0
        while sweeps < MAX_ITERATIONS:  # from below: every iterate is a lower bound
            new = np.maximum(lo[st], F(lo))
            sweeps += 1
            done = np.all(np.abs(new - lo[st]) <= tol * np.maximum(1.0, np.abs(new)))
            lo[st] = new
            if done:
                break
        if not cost:  # from 1 (above): every iterate is an upper bound
            while sweeps < MAX_ITERATIONS:
                new = np.minimum(hi[st], F(hi))
                sweeps += 1
                hi[st] = new
                if np.all(new - lo[st] <= precision * np.maximum(abs(new), 1e-300)):
                    break
            return sweeps
        if not seek_upper:
            hi[st] = np.inf
            return sweeps
        delta = precision  # optimistic: a guess U with F(U) <= U is an upper bound
        for _ in range(8):
            U = hi.copy()
            U[st] = lo[st] + delta * (np.abs(lo[st]) + 1.0)
            for _ in range(30):
                FU = F(U)
                sweeps += 1
                if np.all(FU <= U[st]):
                    hi[st] = FU
                    return sweeps
                U[st] = np.maximum(FU, lo[st])
            delta *= 10.0
        hi[st] = np.inf
        return sweeps

    def _greedy(self, V: np.ndarray, objective: str, allowed: np.ndarray | None) -> np.ndarray:
        """The first best row of every state for V (robust row values); on a restricted structure
        of every state ahead, the others keep their first row."""
        out = self.am.groups[:-1].copy()
        if self.structure.within is None:
            rv = self.row_values(V, objective)
            if allowed is not None:
                rv = np.where(allowed, rv, -np.inf if objective == "safety" else np.inf)
            best = self._best(rv, objective, None)
            rows = _first_best(rv, best[self.am.state_of], self.am.state_of, objective)
            out[self.am.state_of[rows]] = rows
            return out
        cov = self.structure.covered()
        rv = self.row_values(V, objective, cov.part)
        if allowed is not None:
            rv = np.where(allowed[cov.rows], rv, -np.inf if objective == "safety" else np.inf)
        red = np.maximum if objective == "safety" else np.minimum
        best = red.reduceat(rv, cov.groups[:-1]) if len(rv) else np.zeros(0)
        local = _first_best(rv, best[cov.state_of], cov.state_of, objective)
        out[cov.states[cov.state_of[local]]] = cov.rows[local]
        return out

    def near_optimal_rows(self, V: np.ndarray, tol: float) -> np.ndarray:
        """bool[rows]: the rows whose robust safety under V is within ``tol`` of their state's best
        (the lexicographic plan keeps only those); on a restricted structure, of the states ahead
        (the others' rows are all kept)."""
        if self.structure.within is None:
            rv = self.row_values(V, "safety")
            best = self._best(rv, "safety", None)
            return rv >= best[self.am.state_of] - tol
        cov = self.structure.covered()
        rv = self.row_values(V, "safety", cov.part)
        best = np.maximum.reduceat(rv, cov.groups[:-1]) if len(rv) else np.zeros(0)
        out = np.ones(self.R, dtype=bool)
        out[cov.rows] = rv >= best[cov.state_of] - tol
        return out


def _first_best(rv: np.ndarray, best: np.ndarray, state_of: np.ndarray, objective: str) -> np.ndarray:
    """The index of each state's first row within 1e-12 (relative, at least absolute) of its best
    (``best``: per row, its state's), one per state that has a row."""
    scale = np.maximum(1.0, np.abs(best))
    near = (rv >= best - 1e-12 * scale) if objective == "safety" else (rv <= best + 1e-12 * scale)
    rows = np.flatnonzero(near)
    _, first = np.unique(state_of[rows], return_index=True)
    return rows[first]


def _corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The box's 2^n corners, one per row."""
    return np.array(np.meshgrid(*[[a, b] for a, b in zip(lo, hi)], indexing="ij")).reshape(len(lo), -1).T


def _at_corners(
    base: np.ndarray, G: np.ndarray, Hv: np.ndarray, corners: np.ndarray, products: list, minimise: bool
) -> np.ndarray:
    """Each row's multilinear value at nature's best corner (least when it minimises)."""
    mono = np.stack([np.prod(corners[:, list(idx)], axis=1) for idx in products], axis=1)
    values = base[:, None] + G @ corners.T + Hv @ mono.T  # rows x corners
    return values.min(axis=1) if minimise else values.max(axis=1)


def deterministic(am: AffineModel, rows: np.ndarray) -> np.ndarray:
    """One probability per row for a deterministic policy given as a global row per state."""
    probs = np.zeros(len(am.indptr) - 1)
    probs[np.asarray(rows, dtype=np.int64)] = 1.0
    return probs
