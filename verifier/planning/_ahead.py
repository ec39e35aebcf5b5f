"""The affine model restricted to the states ahead of the current one, as local arrays, and the
linear system of a deterministic policy on all of them.

The states ahead (:meth:`twinguard.verifier.planning.engine.Engine.ahead`) are closed under
successors up to done states, where every value a plan uses is 0 (the cost ends there, and the
one-step probability of crashing is collected on the way in). So the min-cost and the min-unsafe
problems restricted to them are problems on their own: a row's entries into done states only leave
(they carry no value), and a row's reward is its cost, or its one-step probability of entering a
crash state that is not a goal.

Everything is numbered locally (``n`` states, ``m`` rows, in the model's order) and instantiated at
an estimate by three vector operations on the restricted affine data; a model's polynomial entries
(products of parameters: affine.py) take their values from the functions the rows ahead use,
each evaluated once per estimate, with the error bound the certified solves count. The arrays are built once
per set of states ahead (it changes only when something irreversible happens: a panel's damage, a
delivery), a policy's system once per policy (the optimal policy changes rarely between estimates).
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components

from twinguard.verifier.core.tolerances import POLYNOMIAL_ULPS

from ._graphs import ranges
from .affine import AffineModel

EPS = sys.float_info.epsilon


class Ahead:
    """The affine model on the states of ``mask`` (closed under successors up to done states)."""

    def __init__(self, am: AffineModel, mask: np.ndarray):
        self.am = am
        self.key = mask.tobytes()
        self.states = np.flatnonzero(mask).astype(np.int64)
        n = self.n = len(self.states)
        self.pos = np.full(am.n_states, -1, dtype=np.int64)
        self.pos[self.states] = np.arange(n)
        lo, hi = am.groups[self.states], am.groups[self.states + 1]
        if np.any(hi <= lo):
            raise ValueError("a state ahead has no choice")
        self.rows = ranges(lo, hi)  # global row of each local row
        m = self.m = len(self.rows)
        self.groups = np.concatenate([[0], np.cumsum(hi - lo)]).astype(np.int64)
        self.starts = self.groups[:-1]
        self.state_of = np.repeat(np.arange(n, dtype=np.int64), hi - lo)
        lengths = np.diff(am.indptr)[self.rows]
        entries = ranges(am.indptr[self.rows], am.indptr[self.rows + 1])
        row_of = np.repeat(np.arange(m, dtype=np.int64), lengths)
        target = am.indices[entries]
        col = self.pos[target]
        inside = col >= 0
        if not np.all(inside | am.done[target]):
            raise ValueError("the states ahead are not closed under successors up to done states")
        kept = entries[inside]
        self.indices = col[inside].astype(np.int32)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(row_of[inside], minlength=m))]).astype(np.int32)
        self.const, self.coef, self.param = am.const[kept], am.coef[kept], am.param[kept]
        into = ~inside & (am.crash & ~am.goal)[target]  # the entries that crash
        self.crash_row = row_of[into]
        crashing = entries[into]
        self.crash = (am.const[crashing], am.coef[crashing], am.param[crashing])
        c0, c1, cp = am.cost
        self.cost = (c0[self.rows], c1[self.rows], cp[self.rows])
        # the polynomial entries among the kept and the crashing ones (their affine data is 0:
        # affine.py), the model's functions they take their values from, and each one's row
        slot = np.full(len(am.const), -1, dtype=np.int64)
        slot[am.poly_entries] = am.poly_function
        inner, crash_fn = slot[kept], slot[crashing]
        self.poly_at, self.crash_poly_at = np.flatnonzero(inner >= 0), np.flatnonzero(crash_fn >= 0)
        self.functions = np.unique(np.concatenate([inner[self.poly_at], crash_fn[self.crash_poly_at]]))
        self.poly_slot = np.searchsorted(self.functions, inner[self.poly_at])
        self.crash_poly_slot = np.searchsorted(self.functions, crash_fn[self.crash_poly_at])
        self.poly_rows = np.concatenate([row_of[inside][self.poly_at], self.crash_row[self.crash_poly_at]])
        # the rounding of a row's sum r + sum_j p_j v_j of non-negative terms: (row length + 2)
        # roundings (Higham's gamma; the 1 % bounds the exact sum of the terms by the computed one)
        self.gamma = (lengths.astype(np.float64) + 2.0) * EPS * 1.01
        # a row's computed value lowered (raised) by these factors is below (above) its exact value
        # with room for the few operations that use it (policy_iteration.certify_optimum)
        self.below = 1.0 - self.gamma - 6.0 * EPS
        self.above = (1.0 + self.gamma) * (1.0 + 6.0 * EPS)
        self.longest = int(lengths.max(initial=1))
        self.gamma_max = float(self.gamma.max(initial=0.0))
        self._system: System | None = None

    def point(self, q: dict[str, float]) -> np.ndarray:
        """The parameter values in the affine model's order, then a 0 for the constant entries."""
        return np.array([float(q[k]) for k in self.am.parameters] + [0.0])

    @property
    def polynomial(self) -> bool:
        """Does some row ahead have a polynomial entry (a product of parameters: affine.py)?"""
        return len(self.functions) > 0

    def function_values(self, qv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The values at ``qv`` of the polynomial functions the rows ahead use (``functions``) and
        their rigorous error bounds (:meth:`AffineModel.function_values`): only those, vectorised."""
        return self.am.function_values(qv[:-1], self.functions)

    def matrix(self, qv: np.ndarray, fv: np.ndarray | None = None) -> sp.csr_matrix:
        """The rows ahead at the point ``qv`` (:meth:`point`): m x n, entries into done states
        dropped; ``fv``: :meth:`function_values` at ``qv`` when the caller has them."""
        data = self.const + self.coef * qv[self.param]
        if self.polynomial:
            data[self.poly_at] = (self.function_values(qv)[0] if fv is None else fv)[self.poly_slot]
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.m, self.n))

    def reward(self, qv: np.ndarray, kind: str, fv: np.ndarray | None = None) -> np.ndarray:
        """Each row's reward at ``qv``: its expected cost (``cost``) or its one-step probability of
        entering a crash state that is not a goal (``unsafe``)."""
        if kind == "cost":
            c0, c1, cp = self.cost
            return c0 + c1 * qv[cp]
        const, coef, param = self.crash
        into = const + coef * qv[param]
        if self.polynomial:
            into[self.crash_poly_at] = (self.function_values(qv)[0] if fv is None else fv)[self.crash_poly_slot]
        return np.bincount(self.crash_row, into, minlength=self.m)

    def deviation(self, fv: np.ndarray, ferr: np.ndarray) -> float:
        """The largest sum, over a row ahead, of its polynomial entries' instantiation errors: per
        entry the larger of its rigorous error bound against the exact value and
        :data:`POLYNOMIAL_ULPS` epsilons of it (its distance to Storm's instantiation); 0 on an
        affine model (whose entries policy_iteration allows for separately)."""
        if not self.polynomial:
            return 0.0
        each = np.maximum(ferr, POLYNOMIAL_ULPS * EPS * np.abs(fv))
        per_row = np.bincount(self.poly_rows, np.concatenate([each[self.poly_slot], each[self.crash_poly_slot]]))
        return float(per_row.max(initial=0.0)) * (1.0 + self.gamma_max)  # the row sum's own rounding

    def instantiate(self, q: dict[str, float]) -> tuple[sp.csr_matrix, tuple[np.ndarray, np.ndarray], float]:
        """The rows ahead at q, their rewards (cost, unsafe) and their polynomial entries'
        :meth:`deviation` (each function evaluated once)."""
        qv = self.point(q)
        if not self.polynomial:
            return self.matrix(qv), (self.reward(qv, "cost"), self.reward(qv, "unsafe")), 0.0
        fv, ferr = self.function_values(qv)
        rewards = (self.reward(qv, "cost"), self.reward(qv, "unsafe", fv))
        return self.matrix(qv, fv), rewards, self.deviation(fv, ferr)

    def system(self, sel: np.ndarray, reuse_order: bool = False) -> System:
        """The system of the policy choosing local row ``sel[i]`` at state i (the last one kept);
        ``reuse_order``: the last system's topological order is kept where it still orders the new
        policy's chain (:class:`System`)."""
        if self._system is None or not np.array_equal(self._system.sel, sel):
            self._system = System(self, sel, like=self._system if reuse_order else None)
        return self._system


class System:
    """A deterministic policy's chain on the states ahead: its rows' entries (into the restricted
    matrix), and the order of its graph's strong components, successors first (scipy numbers them
    so; checked on every edge). An acyclic policy's I - P is lower triangular in that order, and
    one substitution solves it; a cyclic one's is block lower triangular, and SuperLU factors it
    without reordering (its blocks, loops of a few states, are all the fill); where the numbering
    is not an order, SuperLU solves it as it is.

    ``like``: an acyclic system of the same states ahead whose order is tried first. Where every
    edge of this policy's chain goes from a state to one strictly earlier in that order, the order
    is a topological order of this chain too (so the chain is acyclic) and the strong components are
    not searched for. The substitution then sums in that order: the values may differ from those in
    scipy's order in the last bits, and their residual bounds are computed for what was computed."""

    acyclic: bool
    blocks: bool
    rank: np.ndarray  # each state's position in the order (acyclic or blocks)
    order: np.ndarray  # the states in the order

    def __init__(self, ahead: Ahead, sel: np.ndarray, like: System | None = None):
        self.ahead, self.sel = ahead, np.array(sel, dtype=np.int64, copy=True)
        n = ahead.n
        lo, hi = ahead.indptr[self.sel].astype(np.int64), ahead.indptr[self.sel + 1].astype(np.int64)
        self.entries = ranges(lo, hi)
        self.counts = counts = hi - lo
        self.indices = ahead.indices[self.entries]
        self.indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
        owner = np.repeat(np.arange(n), counts)
        if (
            like is not None
            and like.ahead is ahead
            and like.acyclic
            and bool(np.all(like.rank[owner] > like.rank[self.indices]))
        ):
            self.acyclic, self.blocks = True, False
            self.rank, self.order = like.rank, like.order
            self._lower()
            return
        graph = sp.csr_matrix((np.ones(len(self.entries)), self.indices, self.indptr), shape=(n, n))
        n_comp, label = connected_components(graph, directed=True, connection="strong")
        self.acyclic = n_comp == n and bool(np.all(label[owner] > label[self.indices]))
        self.blocks = not self.acyclic and bool(np.all(label[owner] >= label[self.indices]))
        if self.acyclic:
            self.rank = label.astype(np.int64)  # each state's position in the order
        elif self.blocks:
            self.rank = np.empty(n, dtype=np.int64)
            self.rank[np.argsort(label, kind="stable")] = np.arange(n)
        if self.acyclic or self.blocks:
            self.order = np.empty(n, dtype=np.int64)
            self.order[self.rank] = np.arange(n)
            self._lower()

    def _lower(self) -> None:
        """I - P in the order (lower triangular, unit diagonal), in columns for the substitution:
        built once with each entry's source (its index in P's data; the diagonal's is one past the
        end, where the solve puts its 1) carried along as its value, filled per estimate."""
        n = self.ahead.n
        c = self.counts[self.order]
        perm = ranges(self.indptr[self.order].astype(np.int64), self.indptr[self.order + 1].astype(np.int64))
        indptr = np.concatenate([[0], np.cumsum(c + 1)])
        diagonal = indptr[1:] - 1
        off = np.arange(len(perm)) + np.repeat(np.arange(n), c)  # each row's entries, then its diagonal
        cols = np.empty(int(indptr[-1]), dtype=np.int64)
        cols[diagonal] = np.arange(n)
        cols[off] = self.rank[self.indices[perm]]
        source = np.full(int(indptr[-1]), float(len(self.ahead.indices)))
        source[off] = self.entries[perm]
        L = sp.csr_matrix((source, cols, indptr), shape=(n, n)).tocsc()  # columns come out sorted
        self.source = L.data.astype(np.int64)
        self.lower = (L.indices.astype(np.intc), L.indptr.astype(np.intc))
        self.gamma = self.ahead.gamma[self.sel][self.order]

    def matrix_pattern(self) -> sp.csr_matrix:
        """The policy's graph on the states ahead (ones where P has an entry): n x n."""
        n = self.ahead.n
        return sp.csr_matrix((np.ones(len(self.indices)), self.indices, self.indptr), shape=(n, n))

    def matrix(self, P: sp.csr_matrix) -> sp.csr_matrix:
        """The policy's rows of the restricted matrix P: n x n."""
        n = self.ahead.n
        return sp.csr_matrix((P.data[self.entries], self.indices, self.indptr), shape=(n, n))

    def accumulate(self, P: sp.csr_matrix, b: np.ndarray) -> np.ndarray | None:
        """x = b + P_policy x for one right-hand side, without a residual: a candidate only."""
        solved = self.solve(P, b[None, :], residual=False)
        return None if solved is None else solved[0][0]

    def solve(self, P: sp.csr_matrix, B: np.ndarray, residual: bool = True) -> tuple[np.ndarray, np.ndarray] | None:
        """X = B + P_policy X for each row of B (k x n: one right-hand side per row) and, per row,
        the largest residual |B + P X - X| with the rounding of its own computation added (a bound
        of the exact residual of the computed X); None when the system is singular (a part of the
        policy that never leaves, impossible on a stopping model) or the solution is not finite.
        X itself is an approximation: the caller bounds its error by the residual."""
        n = self.ahead.n
        if self.acyclic:
            negated = np.empty(len(P.data) + 1)
            np.negative(P.data, out=negated[:-1])
            negated[-1] = 1.0
            data = negated.take(self.source)
            Bp = B.take(self.order, axis=1)  # k x n, each right-hand side contiguous
            Y = _substitute(n, data, self.lower, Bp.copy())
            if not np.all(np.isfinite(Y)):
                return None
            L = sp.csc_matrix((data, self.lower[0], self.lower[1]), shape=(n, n))
            bound = np.full(len(B), np.inf)
            for j in range(len(B) if residual else 0):
                R = Bp[j] - L @ Y[j]
                np.abs(R, out=R)
                # B - (I - P) Y: its terms are B, Y and P Y = Y - B + R, all but R non-negative
                bound[j] = np.max(R + self.gamma * (Bp[j] + 2.0 * np.abs(Y[j]) + R), initial=0.0)
            return Y.take(self.rank, axis=1), bound
        Pp = self.matrix(P)
        with warnings.catch_warnings():
            warnings.simplefilter("error", spla.MatrixRankWarning)
            try:
                if self.blocks:
                    negated = np.empty(len(P.data) + 1)
                    np.negative(P.data, out=negated[:-1])
                    negated[-1] = 1.0
                    A = sp.csc_matrix(
                        (negated.take(self.source), self.lower[0].copy(), self.lower[1].copy()), shape=(n, n)
                    )
                    A.sum_duplicates()  # a self-loop's entry meets the diagonal (in place: hence the copies)
                    Y = spla.spsolve(A, np.ascontiguousarray(B.take(self.order, axis=1).T), permc_spec="NATURAL")
                    X = np.asarray(Y).reshape(n, len(B)).T.take(self.rank, axis=1)
                else:
                    X = np.asarray(spla.spsolve((sp.identity(n, format="csc") - Pp).tocsc(), B.T)).reshape(B.T.shape).T
            except (spla.MatrixRankWarning, RuntimeError):
                return None
        if not np.all(np.isfinite(X)):
            return None
        X = np.ascontiguousarray(X)
        gamma = self.ahead.gamma[self.sel]
        bound = np.empty(len(B))
        for j in range(len(B)):
            PX = Pp @ X[j]
            bound[j] = np.max(np.abs(B[j] + PX - X[j]) + gamma * (B[j] + np.abs(PX) + np.abs(X[j])), initial=0.0)
        return X, bound


def _substitute(n: int, data: np.ndarray, pattern: tuple[np.ndarray, np.ndarray], B: np.ndarray) -> np.ndarray:
    """Y with L Y^T = B^T for the unit lower triangular L (columns: ``data`` on ``pattern``) and B
    k x n (its transpose is column-major, as SuperLU wants it: nothing is copied). SuperLU's
    triangular solve as scipy's spsolve_triangular runs it, called directly where this scipy has it
    (spsolve_triangular's own checks and diagonal searches cost more than the solve at this size);
    otherwise spsolve_triangular itself."""
    indices, indptr = pattern
    if _gstrs is not None:
        none = _no_upper(n)  # U = 0: the routine then solves L alone, as spsolve_triangular asks it
        try:
            Y, info = _gstrs("N", n, len(data), data, indices, indptr, n, 0, none[0], none[1], none[2], B.T)
        except (TypeError, ValueError):
            pass
        else:
            if info == 0:
                return np.ascontiguousarray(np.asarray(Y).T)
    L = sp.csc_matrix((data, indices, indptr), shape=(n, n))
    Y = spla.spsolve_triangular(L, B.T, lower=True, unit_diagonal=True, overwrite_A=True, overwrite_b=True)
    return np.ascontiguousarray(np.asarray(Y).T)


def _no_upper(n: int, _cache: dict = {}) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # noqa: B006 -- a cache
    """An empty n x n matrix in columns (data, indices, indptr)."""
    if n not in _cache:
        if len(_cache) > 4:
            _cache.clear()
        _cache[n] = (np.zeros(0), np.zeros(0, dtype=np.intc), np.zeros(n + 1, dtype=np.intc))
    return _cache[n]


_gstrs: Callable[..., Any] | None
try:  # scipy >= 1.15: the routine behind spsolve_triangular
    from scipy.sparse.linalg._dsolve._superlu import gstrs as _superlu_gstrs

    _gstrs = _superlu_gstrs
except ImportError:  # pragma: no cover -- older scipy: spsolve_triangular
    _gstrs = None
