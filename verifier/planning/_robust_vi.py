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
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from twinguard.verifier.core.bounds import Bounds

from ._robust_box import Box
from .affine import AffineModel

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


@dataclass
class Level:
    """States of one height of the condensation, their rows and row groups (local), and whether
    they hold a cycle."""

    states: np.ndarray
    rows: np.ndarray
    groups: np.ndarray
    cyclic: bool


class Structure:
    """The affine model's graph cut into levels: the strongly connected components of the
    non-stopped states, by their height in the condensation (successors first). Computed once per
    model; every box reuses it."""

    def __init__(self, am: AffineModel):
        self.am = am
        S = am.n_states
        owner = am.state_of[np.repeat(np.arange(len(am.indptr) - 1), np.diff(am.indptr))]
        live = ~am.done[owner] & ~am.done[am.indices]
        graph = sp.csr_matrix((np.ones(int(live.sum()), np.int8), (owner[live], am.indices[live])), shape=(S, S))
        n, label = connected_components(graph, directed=True, connection="strong")
        coo = graph.tocoo()
        loops = np.zeros(n, bool)
        loops[label[coo.row[coo.row == coo.col]]] = True
        sizes = np.bincount(label, minlength=n)
        cross = label[coo.row] != label[coo.col]
        dag = sp.csr_matrix(
            (np.ones(int(cross.sum()), np.int8), (label[coo.row][cross], label[coo.col][cross])), shape=(n, n)
        )
        height = _heights(dag)
        self.levels = []
        active = ~am.done
        for h in range(int(height.max(initial=-1)) + 1):
            comps = np.flatnonzero(height == h)
            states = np.flatnonzero(active & np.isin(label, comps))
            if not len(states):
                continue
            counts = np.diff(am.groups)[states]
            rows = _ranges(am.groups[states], am.groups[states + 1])
            groups = np.concatenate([[0], np.cumsum(counts)])
            cyclic = bool((sizes[comps] > 1).any() or loops[comps].any())
            self.levels.append(Level(states=states, rows=rows, groups=groups, cyclic=cyclic))
        self._split: Split | None = None

    def split(self) -> Split:
        """The model's entries split per parameter (made on first use, then kept)."""
        if self._split is None:
            self._split = Split(self.am)
        return self._split


@dataclass
class Rows:
    """Some rows of the affine model with their entries split per parameter: the constant part,
    one coefficient matrix per parameter, and the costs likewise."""

    const: sp.csr_matrix
    coef: list[sp.csr_matrix]
    cost0: np.ndarray
    cost1: list[np.ndarray]
    H: list[sp.csr_matrix] = field(default_factory=list)  # one per product of parameters (Split.products)

    def take(self, rows: np.ndarray) -> Rows:
        return Rows(
            self.const[rows],
            [C[rows] for C in self.coef],
            self.cost0[rows],
            [c[rows] for c in self.cost1],
            [H[rows] for H in self.H],
        )

    def stacked(self) -> sp.csr_matrix:
        """The constant part over the coefficient matrices, one below the other: one product
        gives every part's sums (row by row the same entries in the same order, so the same
        numbers as the separate products), kept after the first call."""
        got = self.__dict__.get("_stacked")
        if got is None:
            got = self.__dict__["_stacked"] = sp.vstack([self.const, *self.coef], format="csr")
        return got


class Split:
    """The affine model's rows split per parameter, whole and per level. They depend on the model
    only, so they are made once per model (:meth:`Structure.split`) and every box reads them."""

    def __init__(self, am: AffineModel):
        R, S = len(am.indptr) - 1, am.n_states
        c0, c1, cp = am.cost
        const, coefs, products = _terms(am)  # every polynomial entry split into its terms
        self.products = [idx for idx, _ in products]  # the index sets of the products of parameters
        self.whole = Rows(
            const=sp.csr_matrix((const, am.indices, am.indptr), shape=(R, S)),
            coef=[sp.csr_matrix((c, am.indices, am.indptr), shape=(R, S)) for c in coefs],
            cost0=np.asarray(c0, dtype=float),
            cost1=[np.where(cp == k, c1, 0.0) for k in range(len(am.parameters))],
            H=[sp.csr_matrix((h, am.indices, am.indptr), shape=(R, S)) for _, h in products],
        )
        self._levels: dict[int, Rows] = {}

    def level(self, lev: Level) -> Rows:
        """The rows of one level of the structure (kept: they are the same for every box)."""
        got = self._levels.get(id(lev))
        if got is None:
            got = self._levels[id(lev)] = self.whole.take(lev.rows)
        return got


def _ranges(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    counts = hi - lo
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return np.repeat(lo - starts, counts) + np.arange(int(counts.sum()))


def _heights(dag: sp.csr_matrix) -> np.ndarray:
    """Each node's longest path to a sink of the (acyclic) condensation."""
    n = dag.shape[0]
    dag.sum_duplicates()
    remaining = np.diff(dag.indptr).astype(np.int64)
    preds = dag.T.tocsr()
    height = np.full(n, -1, dtype=np.int64)
    frontier = np.flatnonzero(remaining == 0)
    level = 0
    while frontier.size:
        height[frontier] = level
        touched, counts = np.unique(
            preds.indices[_ranges(preds.indptr[frontier], preds.indptr[frontier + 1])], return_counts=True
        )
        remaining[touched] -= counts
        frontier = touched[remaining[touched] == 0]
        level += 1
    return height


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
        self.const, self.coef, self.cost0, self.cost1 = whole.const, whole.coef, whole.cost0, whole.cost1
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

    def _affine(self, V: np.ndarray, with_cost: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        base = self.const @ V
        G = np.stack([C @ V for C in self.coef], axis=1) if self.coef else np.zeros((self.R, 0))
        if with_cost:
            base = base + self.cost0
            G = G + np.stack(self.cost1, axis=1) if self.cost1 else G
        Hv = np.stack([H @ V for H in self.H], axis=1) if self.H else None
        return base, G, Hv

    def _nature(self, base: np.ndarray, G: np.ndarray, minimise: bool, Hv: np.ndarray | None = None) -> np.ndarray:
        if Hv is None:
            low_wins = (G >= 0) if minimise else (G < 0)
            q = np.where(low_wins, self.lo, self.hi)
            return base + (G * q).sum(axis=1)
        return _at_corners(base, G, Hv, self.corners, self.products, minimise)

    def row_values(self, V: np.ndarray, objective: str) -> np.ndarray:
        """Each row's value under V with nature's worst reply (min for safety, max for cost)."""
        base, G, Hv = self._affine(V, objective == "cost")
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
        """The first best row of every state for V (robust row values)."""
        rv = self.row_values(V, objective)
        if allowed is not None:
            rv = np.where(allowed, rv, -np.inf if objective == "safety" else np.inf)
        best = self._best(rv, objective, None)
        scale = np.maximum(1.0, np.abs(best))[self.am.state_of]
        near = (
            (rv >= best[self.am.state_of] - 1e-12 * scale)
            if objective == "safety"
            else (rv <= best[self.am.state_of] + 1e-12 * scale)
        )
        rows = np.flatnonzero(near)
        states, first = np.unique(self.am.state_of[rows], return_index=True)
        out = self.am.groups[:-1].copy()
        out[states] = rows[first]
        return out

    def near_optimal_rows(self, V: np.ndarray, tol: float) -> np.ndarray:
        """bool[rows]: the rows whose robust safety under V is within ``tol`` of their state's best
        (the lexicographic plan keeps only those)."""
        rv = self.row_values(V, "safety")
        best = self._best(rv, "safety", None)
        return rv >= best[self.am.state_of] - tol


def _terms(am: AffineModel) -> tuple[np.ndarray, list[np.ndarray], list[tuple[tuple[int, ...], np.ndarray]]]:
    """Per entry, its constant, its coefficient of each parameter and of each product of two or
    more parameters: the affine arrays, with every polynomial entry's function split into its terms
    (multilinear: the caller checked :attr:`AffineModel.multilinear`)."""
    n, nnz = len(am.parameters), len(am.const)
    const = np.array(am.const, dtype=float)
    coefs = [np.where(am.param == k, am.coef, 0.0) for k in range(n)]
    products: dict[tuple[int, ...], np.ndarray] = {}
    for j, f in enumerate(am.functions):
        entries = am.poly_entries[am.poly_function == j]
        for mono, c in f.terms.items():
            idx = tuple(i for i, e in enumerate(mono) if e)
            if not idx:
                const[entries] += float(c)
            elif len(idx) == 1:
                coefs[idx[0]][entries] += float(c)
            else:
                products.setdefault(idx, np.zeros(nnz))[entries] += float(c)
    return const, coefs, sorted(products.items())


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
