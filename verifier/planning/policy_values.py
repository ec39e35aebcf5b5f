"""Numpy on the affine model: the greedy policy of a value vector, and a deterministic policy's
safety and expected cost from a state with rigorous bounds.

Soundness. A policy is evaluated on the chain it induces from the state (typically a few thousand
states, acyclic): in topological order I - P is lower triangular and one substitution solves it;
a cyclic chain is solved by sparse LU (swept by Jacobi to a fixed point where LU fails). Either
way the error of x is at most (I - P)^-1 |residual| <= |residual| x the expected number of steps,
which is added; and the bounds are widened by the rounding error of sums of non-negative
products, as Storm's are (twinguard.verifier.storm.rounding).
"""

from __future__ import annotations

import math
import sys
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import breadth_first_order, connected_components

from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.tolerances import BOUND_INFLATION

from ._graphs import heights, ranges
from .affine import AffineModel

EPS = sys.float_info.epsilon
MAX_SWEEPS = 100_000


def greedy(am: AffineModel, M: sp.csr_matrix, costs: np.ndarray, V: np.ndarray) -> np.ndarray:
    """The global row each state chooses greedily for V (the first of the minimal ones)."""
    q = costs + M @ V
    best = np.minimum.reduceat(q, am.groups[:-1])
    index = np.where(q <= best[am.state_of], np.arange(len(q)), len(q))
    return np.minimum.reduceat(index, am.groups[:-1])


def greedy_for_unsafe(am: AffineModel, M: sp.csr_matrix, U: np.ndarray) -> np.ndarray:
    """The rows that minimise the probability U of crashing first (the safest policy for U)."""
    return greedy(am, M, np.zeros(M.shape[0]), U)


@dataclass
class Chain:
    """A deterministic policy's chain from a state: its states, the MDP entries of their chosen rows
    mapped to chain indices, whether it is acyclic (then the states are in topological order), and
    where the start is."""

    states: np.ndarray
    rows: np.ndarray
    entries: np.ndarray  # index of each chain entry in the MDP's data
    indptr: np.ndarray
    indices: np.ndarray
    acyclic: bool
    start: int = 0  # the start's position in ``states``

    @property
    def size(self) -> int:
        return len(self.states)


class Policy:
    """A deterministic memoryless policy on the affine model: a global row per state, and its state
    graph (built once; each chain from a state is a breadth-first search in it). ``only`` (bool per
    state): the states the policy was planned for, closed under successors up to done states (the
    engine's states ahead); the rows elsewhere mean nothing and give no edges, so that they can
    neither add a cycle nor be evaluated."""

    def __init__(self, am: AffineModel, rows: np.ndarray, only: np.ndarray | None = None):
        self.am, self.rows = am, np.asarray(rows, dtype=np.int64)
        self.only = only
        self.lo, self.hi = am.indptr[self.rows], am.indptr[self.rows + 1]
        self._graph: sp.csr_matrix | None = None

    @property
    def graph(self) -> sp.csr_matrix:
        """The policy's state graph, built on first use (a chain needs it; a policy evaluated on all
        the states ahead does not)."""
        if self._graph is None:
            am = self.am
            entries = ranges(self.lo, self.hi)
            owner = np.repeat(np.arange(am.n_states), self.hi - self.lo)
            live = ~am.done[owner]  # done states absorb: their self-loops are no edges
            if self.only is not None:
                live &= self.only[owner]
            # float64: scipy's graph searches copy a graph of any other type at every call
            graph = sp.csr_matrix(
                (live.astype(np.float64), am.indices[entries], np.concatenate([[0], np.cumsum(self.hi - self.lo)])),
                shape=(am.n_states, am.n_states),
            )
            graph.eliminate_zeros()
            self._graph = graph
        return self._graph

    def choice(self, state: int) -> int:
        return int(self.rows[state])

    def covers(self, state: int) -> bool:
        """Was the policy planned for ``state`` (its chain from there is meaningful)?"""
        return self.only is None or bool(self.only[state] or self.am.done[state])

    def chain(self, start: int) -> Chain:
        """The chain from ``start``: its states in topological order (successors first) when it has
        no cycle, so that I - P is lower triangular (the order is found on the chain alone: a few
        per cent of the states)."""
        if not self.covers(start):
            raise ValueError(f"state {start} is not among the states this policy was planned for")
        states = breadth_first_order(self.graph, int(start), directed=True, return_predecessors=False).astype(np.int64)
        key = _topological_key(sp.csr_matrix(self.graph[states][:, states]))  # the chain's own edges
        if key is None:  # a cycle: solved by LU, not substituted
            return self._chain(np.sort(states), start, acyclic=False)
        return self._chain(states[np.argsort(key, kind="stable")], start, acyclic=True)

    def _chain(self, states: np.ndarray, start: int, *, acyclic: bool) -> Chain:
        pos = np.full(self.am.n_states, -1)
        pos[states] = np.arange(len(states))
        lo, hi = self.lo[states], self.hi[states]
        entries = ranges(lo, hi)
        return Chain(
            states=states,
            rows=self.rows[states],
            entries=entries,
            indptr=np.concatenate([[0], np.cumsum(hi - lo)]),
            indices=pos[self.am.indices[entries]],
            acyclic=acyclic,
            start=int(pos[start]),
        )


def _topological_key(graph: sp.csr_matrix) -> np.ndarray | None:
    """A key per state that every edge decreases (sorting by it puts successors first), or None when
    the graph has a cycle. scipy's strongly connected components come numbered so on a graph
    without cycles; the numbering is checked on every edge, and :func:`._graphs.heights` is the fallback."""
    n, label = connected_components(graph, directed=True, connection="strong")
    coo = graph.tocoo()
    if n < graph.shape[0] or np.any(coo.row == coo.col):
        return None  # a cycle (or a self-loop)
    if np.all(label[coo.row] > label[coo.col]):
        return label.astype(np.int64)
    return heights(graph)


@dataclass
class Evaluation:
    safety: Bounds
    cost: Bounds
    steps: float  # expected number of steps to goal or crash
    sweeps: int


def _system(am: AffineModel, c: Chain, q: dict[str, float]) -> tuple[sp.csr_matrix, np.ndarray]:
    """The chain's P at q (done rows zero: they absorb) and its right-hand sides B: the one-step
    probability of goal, the cost of the chosen row and 1 (a step), zero at done states."""
    P, B, _ = _instantiated(am, c, q)
    return P, B


def _instantiated(am: AffineModel, c: Chain, q: dict[str, float]) -> tuple[sp.csr_matrix, np.ndarray, float]:
    """:func:`_system`, and the largest row sum of its polynomial entries' error bounds."""
    values = np.array([float(q[n]) for n in am.parameters] + [0.0])
    data, errors = am.entry_values_and_errors(q, c.entries)
    n = c.size
    done = am.done[c.states]
    owner = np.repeat(np.arange(n), np.diff(c.indptr))
    P = sp.csr_matrix((np.where(~done[owner], data, 0.0), c.indices, c.indptr), shape=(n, n))
    goal = am.goal[c.states].astype(float)
    rows_cost = am.cost[0][c.rows] + am.cost[1][c.rows] * values[am.cost[2][c.rows]]
    B = np.stack([P @ goal, rows_cost, np.ones(n)], axis=1)
    B[done] = 0.0
    live = np.where(~done[owner], errors, 0.0)
    deviation = float(np.bincount(owner, live, minlength=n).max(initial=0.0)) * (1.0 + 4.0 * EPS)
    return P, B, deviation


def evaluate(am: AffineModel, c: Chain, q: dict[str, float]) -> Evaluation:
    """Safety P[!crash U goal] and expected cost to done of the chain's policy at q, from its start.
    Polynomial entries (products of parameters) add their instantiation errors' largest row sum d
    (:meth:`AffineModel.entry_values_and_errors`) to the residual: d max(1, max x) for the safety
    (entries into goal states are its reward), d max x for the cost."""
    P, B, deviation = _instantiated(am, c, q)
    n = c.size
    if c.acyclic:
        X = substitute(P, B)
        sweeps, residual = 0, np.abs(B + P @ X - X).max(axis=0)
    else:
        X, sweeps, residual = _cyclic(P, B)
    if deviation > 0.0:
        residual = residual + deviation * np.maximum(np.abs(X).max(axis=0), [1.0, 0.0, 0.0]) * (1.0 + 4.0 * EPS)
    k = max(1.0, P.nnz / max(1, n))
    rel = 4.0 * (k + 2.0) * n * EPS  # rounding of non-negative sums over the chain
    tau = float(X[c.start, 2])
    out = []
    for j in (0, 1):
        v = float(X[c.start, j])
        err = rel * abs(v) + residual[j] * (tau * (1.0 + rel) + 1.0) * (1.0 + BOUND_INFLATION)
        out.append(Bounds(v, math.nextafter(v - err, -math.inf), math.nextafter(v + err, math.inf)))
    safety = Bounds(min(1.0, max(0.0, out[0].value)), max(0.0, out[0].lower), min(1.0, out[0].upper))
    crashes, goals = am.crash[c.states].any(), am.goal[c.states].any()
    if am.goal[c.states[c.start]]:  # !crash U goal holds at a goal state at once (even a crash one)
        safety = Bounds.exact(1.0)
    elif not crashes and c.acyclic:  # every path ends in goal: exactly 1, by the graph alone
        safety = Bounds.exact(1.0)
    elif not goals:  # no path reaches goal: exactly 0
        safety = Bounds.exact(0.0)
    return Evaluation(
        safety=safety, cost=Bounds(out[1].value, max(0.0, out[1].lower), out[1].upper), steps=tau, sweeps=sweeps
    )


def substitute(P: sp.csr_matrix, B: np.ndarray) -> np.ndarray:
    """X = B + P X where P is strictly lower triangular once its zeros are dropped (an acyclic chain
    in topological order, successors first; done rows zero): one forward substitution on I - P,
    built directly with its unit diagonal last in each row, so that scipy copies nothing."""
    P = P.copy()
    P.eliminate_zeros()
    n = P.shape[0]
    indptr: np.ndarray = P.indptr + np.arange(n + 1, dtype=P.indptr.dtype)  # (numpy's stubs say float64)
    diagonal = indptr[1:] - 1
    off = np.ones(int(indptr[-1]), dtype=bool)
    off[diagonal] = False
    indices = np.empty(int(indptr[-1]), dtype=np.int32)
    data = np.empty(int(indptr[-1]))
    indices[diagonal], data[diagonal] = np.arange(n), 1.0
    indices[off], data[off] = P.indices, -P.data
    A = sp.csr_matrix((data, indices, indptr), shape=(n, n))
    A.sort_indices()
    return spla.spsolve_triangular(
        A, np.array(B, dtype=np.float64), lower=True, unit_diagonal=True, overwrite_A=True, overwrite_b=True
    )


def _cyclic(P: sp.csr_matrix, B: np.ndarray) -> tuple[np.ndarray, int, np.ndarray]:
    """X = B + P X on a cyclic chain: one sparse LU solve of (I - P) X = B, or, where that fails
    (a part of the chain that never leaves makes I - P singular), Jacobi sweeps: (X, sweeps,
    residual per column). The bounds come from the residual either way."""
    n = P.shape[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error", spla.MatrixRankWarning)
        try:
            X = np.asarray(spla.spsolve((sp.identity(n, format="csc") - P).tocsc(), B)).reshape(B.shape)
        except (spla.MatrixRankWarning, RuntimeError):
            X = None
    if X is None or not np.all(np.isfinite(X)):
        return _fixpoint(P, B)
    return X, 0, np.abs(B + P @ X - X).max(axis=0)


def _fixpoint(P: sp.csr_matrix, B: np.ndarray) -> tuple[np.ndarray, int, np.ndarray]:
    """X = B + P X on a cyclic chain, by Jacobi sweeps from B until the change is below 1e-15
    relative: (X, sweeps, residual per column)."""
    X = B.copy()
    for sweep in range(1, MAX_SWEEPS + 1):
        Y = B + P @ X
        if np.all(np.abs(Y - X) <= 1e-15 * np.maximum(1.0, np.abs(Y))):
            return Y, sweep, np.abs(B + P @ Y - Y).max(axis=0)
        X = Y
    raise ArithmeticError(f"the policy's chain did not settle in {MAX_SWEEPS} sweeps")
