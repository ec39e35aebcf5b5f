"""The runtime shield's numbers (twinguard.verifier.monitor.shield): a certified lower bound L(s) of
the best achievable safety at every state ahead, and per action a sound lower bound of
Q_L(s, a) = sum_s' P(s' | s, a) L(s').

L starts as the safety of one policy -- the safest policy Storm finds at the estimate
(:meth:`Engine.safest <.engine.Engine.safest>`), or the robust planner's safest policy with nature's
worst corner per row -- bounded from below on its chain over *every* state ahead (not only the
states it reaches itself) by the inductive certificate of twinguard.verifier.core.inductive. What
makes it sound is the check that follows, with the shield's own sums: L is *inductive* -- at every
decision state ahead some action has Q_L(s, a) >= L(s) -- and L is lowered where that check fails
(a floor that still fails it is a CertificateError). An inductive L with L = 1 at goal states, 0 at
crash and other done states and 0 <= L <= 1 is below the best safety from every state, for every q
of the box, on a model where every scheduler ends in goal or crash (flying an action of greatest
Q_L makes L a bounded submartingale that ends at 1 on goal and 0 elsewhere); and it is what keeps
the shield from running out of allowed actions while q stays where it is.

Sums counted downwards. A row's value is computed in floating point and lowered by its rounding
error: (terms + parameters + SHIELD_ROUNDINGS) machine epsilons of the magnitude of its terms, 1 %
more (twinguard.verifier.core.tolerances). Over a box, the value is the least over every q in it --
each probability is ``const + coef * q[param]``, so a row's value is affine in q and its least value
lies at a corner per parameter; its lower bound counts the rounding of every term the same way.
Every Q reported is <= the exact sum for every q of the box (a point: lo = hi).

Sub-steps. A manoeuvre of the UAV model passes through an intermediate state (the panel-2 ``wear``
sub-step, no decision). The shield decides at decision states only, so an action's Q looks
through such states: the value of an intermediate state is the sound lower bound of its own row's
value (repeated until a chain of them settles), and Q_L(s, a) is the lower bound of the expected L
at the state the whole manoeuvre ends in.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import spsolve

from twinguard.verifier.core.errors import CertificateError, UsageError
from twinguard.verifier.core.inductive import fixed_point_bounds
from twinguard.verifier.core.tolerances import SHIELD_ROUNDINGS

from ._graphs import heights
from ._robust_box import Box, point_box
from .affine import AffineModel
from .engine import Engine
from .robust import RobustPlanner

EPS = sys.float_info.epsilon
TINY = np.finfo(float).tiny
LOOK_THROUGH = 16  # at most this many intermediate states in a row (the UAV model has one)
REPAIRS = 20  # rounds of lowering L where its own check fails (none are expected)
ENTRY_ERROR = 2.0 * EPS  # a chain entry const + coef * q is rounded twice


@dataclass(frozen=True)
class Floor:
    """The shield's numbers at one estimate (or box) from one state: ``lower`` is L per state (0 at
    the states not ahead, which no flight from ``state`` reaches), ``q`` the sound lower bound of
    Q_L per row (choice) -- meaningful at the rows of decision states ahead."""

    state: int
    lower: np.ndarray
    q: np.ndarray
    ahead: np.ndarray

    def at(self, s: int) -> float:
        return float(self.lower[s])

    def q_of(self, row: int) -> float:
        return float(self.q[row])


class FloorArrays:
    """The affine model split per parameter, with the magnitudes for the rounding bounds (built once
    per model), and which states decide: neither done nor intermediate."""

    def __init__(self, am: AffineModel, intermediate: np.ndarray) -> None:
        self.am = am
        R, S = len(am.indptr) - 1, am.n_states
        shape = (R, S)
        self.const = sp.csr_matrix((am.const, am.indices, am.indptr), shape=shape)
        self.const_abs = sp.csr_matrix((np.abs(am.const), am.indices, am.indptr), shape=shape)
        self.coef = []
        self.coef_abs = []
        for k in range(len(am.parameters)):
            c = np.where(am.param == k, am.coef, 0.0)
            self.coef.append(sp.csr_matrix((c, am.indices, am.indptr), shape=shape))
            self.coef_abs.append(sp.csr_matrix((np.abs(c), am.indices, am.indptr), shape=shape))
        terms = np.diff(am.indptr).astype(np.float64)
        self.gamma = (terms + len(am.parameters) + SHIELD_ROUNDINGS) * EPS * 1.01
        self.underflow = (terms + len(am.parameters) + 1.0) * TINY
        self.intermediate = np.asarray(intermediate, dtype=bool) & ~am.done
        self.first_row = am.groups[:-1]
        self.deciding = ~am.done & ~self.intermediate & (np.diff(am.groups) > 0)

    def _ends(self, box: Box) -> tuple[np.ndarray, np.ndarray]:
        names = self.am.parameters
        if sorted(box.names) != sorted(names):
            raise UsageError(f"the shield's box bounds {box.names}, the model has {names}")
        return np.array([box.lo(n) for n in names]), np.array([box.hi(n) for n in names])

    def row_lower(self, V: np.ndarray, box: Box) -> np.ndarray:
        """Per row, a sound lower bound of min over q in ``box`` of sum_j P_q(row, j) V(j), V >= 0."""
        lo, hi = self._ends(box)
        value = self.const @ V
        magnitude = self.const_abs @ V
        for k, (C, Cabs) in enumerate(zip(self.coef, self.coef_abs)):
            g = C @ V
            value = value + np.minimum(g * lo[k], g * hi[k])
            magnitude = magnitude + (Cabs @ V) * max(abs(lo[k]), abs(hi[k]))
        return np.maximum(value - self.gamma * magnitude - self.underflow, 0.0)

    def look_through(self, L: np.ndarray, box: Box, ahead: np.ndarray) -> np.ndarray:
        """L with each intermediate state ahead valued by the lower bound of its row's value, until
        a chain of intermediate states settles."""
        inter = np.flatnonzero(self.intermediate & ahead)
        out = L.copy()
        if not len(inter):
            return out
        rows = self.first_row[inter]
        for _ in range(LOOK_THROUGH):
            new = self.row_lower(out, box)[rows]
            if np.array_equal(new, out[inter]):
                return out
            out[inter] = new
        raise UsageError(
            f"the model's intermediate states (no decision) form chains longer than {LOOK_THROUGH} steps or a cycle",
            hint="the shield decides at decision states only",
        )

    def action_values(self, L: np.ndarray, box: Box, ahead: np.ndarray) -> np.ndarray:
        """Per row, the sound lower bound of Q_L over the whole manoeuvre (through its sub-steps)."""
        return self.row_lower(self.look_through(L, box, ahead), box)

    def _best(self, q: np.ndarray) -> np.ndarray:
        """Per state, its greatest row value (0 for a state without rows)."""
        g = self.am.groups
        has = np.diff(g) > 0
        out = np.zeros(self.am.n_states)
        out[has] = np.maximum.reduceat(q, g[:-1][has])
        return out

    def floor(self, state: int, rows: np.ndarray, ahead: np.ndarray, box: Box, candidate: np.ndarray | None) -> Floor:
        """The floor of the policy ``rows`` (a global row per state, meaningful ahead) over ``box``:
        its safety bounded from below on its chain over the states ahead, where nature answers each
        row with the corner that is worst for ``candidate`` (an approximation of the policy's safety;
        None for a point box), then checked to be inductive with :meth:`action_values`."""
        am = self.am
        idx = np.flatnonzero(ahead)
        goal = am.goal.astype(np.float64)
        chain_rows = np.asarray(rows, dtype=np.int64)[idx]
        L = np.zeros(am.n_states)
        L[am.goal] = 1.0
        if len(idx):
            P = self._chain(chain_rows, box, candidate)
            A, b = sp.csr_matrix(P[:, idx]), P @ goal
            got = fixed_point_bounds(A, b, entry_error=ENTRY_ERROR, solution=_solve(A, b))
            if got is None:
                raise CertificateError(
                    f"the shield could not certify a lower bound of the best safety from state {state} "
                    f"(the safest policy's chain over {len(idx)} states ahead)"
                )
            L[idx] = np.clip(got[1], 0.0, 1.0)
        for _ in range(REPAIRS):
            q = self.action_values(L, box, ahead)
            best = self._best(q)
            fails = ahead & self.deciding & (L > best)
            if not fails.any():
                return Floor(state=int(state), lower=L, q=q, ahead=ahead)
            L = np.where(fails, best, L)
        raise CertificateError(
            f"the shield's lower bound of the best safety from state {state} is not inductive at "
            f"{int(fails.sum())} state(s) after {REPAIRS} repairs"
        )

    def _chain(self, rows: np.ndarray, box: Box, candidate: np.ndarray | None) -> sp.csr_matrix:
        """The policy's rows as a matrix (rows x states) at nature's corner per row and parameter."""
        am = self.am
        lo, hi = self._ends(box)
        if candidate is None or np.array_equal(lo, hi):
            q = np.broadcast_to(lo, (len(rows), len(lo)))
        else:
            g = np.stack([C[rows] @ candidate for C in self.coef], axis=1) if self.coef else np.zeros((len(rows), 0))
            q = np.where(g >= 0.0, lo, hi)  # the least value: the low end where V grows with q
        lo_e, hi_e = am.indptr[rows], am.indptr[rows + 1]
        counts = hi_e - lo_e
        entries = np.repeat(lo_e - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts) + np.arange(counts.sum())
        owner = np.repeat(np.arange(len(rows)), counts)
        param = am.param[entries]
        values = np.where(param >= 0, q[owner, np.maximum(param, 0)] if q.shape[1] else 0.0, 0.0)
        data = am.const[entries] + am.coef[entries] * values
        indptr = np.concatenate([[0], np.cumsum(counts)])
        return sp.csr_matrix((data, am.indices[entries], indptr), shape=(len(rows), am.n_states))


def _solve(A: sp.csr_matrix, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x = b + A x and the expected steps t = 1 + A t on a chain's transient part: one sparse LU
    with the states in topological order of their strongly connected components (successors
    first), where the factors barely fill (a policy's chain is acyclic but for a few components)."""
    m = A.shape[0]
    graph = sp.csr_matrix((np.ones(A.nnz), A.indices, A.indptr), shape=A.shape)
    n, label = connected_components(graph, directed=True, connection="strong")
    coo = graph.tocoo()
    cross = label[coo.row] != label[coo.col]
    dag = sp.csr_matrix((np.ones(int(cross.sum())), (label[coo.row][cross], label[coo.col][cross])), shape=(n, n))
    dag.sum_duplicates()
    height = heights(dag)
    assert height is not None  # the condensation is acyclic
    order = np.argsort(height[label], kind="stable")
    I_A = (sp.identity(m, format="csc") - sp.csr_matrix(A[order][:, order])).tocsc()
    X = np.asarray(spsolve(I_A, np.stack([b[order], np.ones(m)], axis=1), permc_spec="NATURAL")).reshape(m, 2)
    out = np.empty_like(X)
    out[order] = X
    return out[:, 0], out[:, 1]


def point_floor(arrays: FloorArrays, engine: Engine, q: dict[str, float], state: int) -> Floor:
    """The floor at the point estimate ``q`` from ``state`` (the engine's safest policy)."""
    ahead = _ahead(engine, state)
    policy, _ = engine.safest(q, state, ahead)
    return arrays.floor(state, policy.rows, ahead, point_box(q), None)


def box_floor(arrays: FloorArrays, engine: Engine, planner: RobustPlanner, box: Box, state: int) -> Floor:
    """The floor over ``box`` from ``state`` (the robust planner's safest policy against the box)."""
    ahead = _ahead(engine, state)
    robust = planner.arrays(box).solve("safety", precision=planner.precision)
    assert robust.rows is not None  # the robust optimum comes with its rows
    return arrays.floor(state, robust.rows, ahead, box, robust.lower)


def _ahead(engine: Engine, state: int) -> np.ndarray:
    ahead: np.ndarray | None = engine.ahead(state)
    if ahead is None:
        raise UsageError(
            "the shield needs a model on which every scheduler ends in goal or crash almost surely "
            "(its guarantee is a martingale stopped there)",
            hint="fly this model without --pilot",
        )
    return ahead
