"""A deterministic plan's worst case over a box, on its own chain from the current state, and the
inductive certificate that proves it without Storm.

The plan fixes one row per state; what is left is nature's choice of q in the box B at every
state of the plan's chain (the (s, a)-rectangular relaxation of twinguard.verifier.planning._robust_vi,
which parameter lifting makes too). Nature's best reply at a state is a corner of B (every entry
is multilinear in q), so nature's problem is a finite MDP on the chain: its optimal values are found
here by policy iteration over the corners -- a sparse LU solve of the chain at nature's current
corners, then each state's corner improved, from the corners of the step before where given (they
change little as the box moves). Nothing of that iteration is trusted.

The certificate (:func:`check`) is independent of it: for the chain's robust operator F (nature
minimises safety, maximises cost; the plan's rows fixed), a vector L with F(L) >= L at every
state of the chain is a lower bound of the robust value and U with F(U) <= U an upper bound --
the chain stops almost surely for every q of B (a graph fact the caller checked), so F has one
fixed point and its iterates from L (U) rise (fall) to it. F is evaluated over all corners of B
from the model's entries, and each inequality is checked with the rounding of every sum counted
against it (the entries' own rounding from their exact values included). The candidates are the
iteration's values moved by a multiple of T, a certified upper bound of the expected number of
steps to goal or crash whatever nature does (1 + max_q P_q T <= T, checked the same way): then
F(x - dT) >= F(x) - d(T - 1), so a d above the residual of x passes.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from ._robust_box import Box
from .affine import AffineModel
from .policy_values import Chain

EPS = sys.float_info.epsilon
TINY = np.finfo(float).tiny
MAX_ROUNDS = 60  # nature's policy iteration: improvements before the plan is left to the fallback
SLACK_TRIES = (2.0, 32.0, 1024.0)  # multiples of the residual tried as the candidates' distance


@dataclass
class Terms:
    """The model's entries split into their terms, per entry of the matrix (once per model)."""

    const: np.ndarray  # float64[nnz]
    coef: np.ndarray  # float64[k, nnz]: the coefficient of each parameter
    prod: np.ndarray  # float64[m, nnz]: the coefficient of each product of parameters
    products: list[tuple[int, ...]]


def terms_of(am: AffineModel) -> Terms:
    from ._robust_vi import _terms

    const, coefs, products = _terms(am)
    nnz = len(const)
    coef = np.array(coefs).reshape(len(am.parameters), nnz)
    prod = np.array([h for _, h in products]).reshape(len(products), nnz)
    return Terms(const=const, coef=coef, prod=prod, products=[idx for idx, _ in products])


class RobustChain:
    """The plan's chain from its start with its entries split into terms, the box's corners, and the
    robust operator of each objective over them (one matrix product for all terms)."""

    def __init__(self, am: AffineModel, terms: Terms, chain: Chain, box: Box):
        self.am, self.chain = am, chain
        n = chain.size
        self.n = n
        e = chain.entries
        self.done = am.done[chain.states]
        self.live = ~self.done
        owner = np.repeat(np.arange(n), np.diff(chain.indptr))
        keep = self.live[owner]  # done states absorb: their rows give no terms
        lo = np.array([box.lo(p) for p in am.parameters])
        hi = np.array([box.hi(p) for p in am.parameters])
        k, m = len(am.parameters), len(terms.products)
        self.k, self.m = k, m
        self.corners = np.array(np.meshgrid(*[[a, b] for a, b in zip(lo, hi)], indexing="ij")).reshape(k, -1).T
        self.mono = (
            np.stack([np.prod(self.corners[:, list(idx)], axis=1) for idx in terms.products], axis=1)
            if m
            else np.zeros((len(self.corners), 0))
        )
        qmax = np.maximum(np.abs(lo), np.abs(hi))
        mmax = np.array([np.prod(qmax[list(idx)]) for idx in terms.products]) if m else np.zeros(0)

        def mat(data: np.ndarray) -> sp.csr_matrix:
            return sp.csr_matrix((np.where(keep, data, 0.0), chain.indices, chain.indptr), shape=(n, n))

        parts = [terms.const[e], *terms.coef[:, e], *terms.prod[:, e]]
        self.stacked = sp.vstack([mat(d) for d in parts], format="csr")
        weights = np.concatenate([[1.0], qmax, mmax])
        self.magnitude = sp.csr_matrix(
            (np.where(keep, sum(np.abs(d) * w for d, w in zip(parts, weights)), 0.0), chain.indices, chain.indptr),
            shape=(n, n),
        )
        self.parts = parts
        c0, c1, cp = am.cost
        rows = chain.rows
        self.cost0 = np.where(self.live, np.asarray(c0, float)[rows], 0.0)
        self.cost1 = np.stack(
            [np.where(self.live & (cp[rows] == j), np.asarray(c1, float)[rows], 0.0) for j in range(k)], axis=1
        )
        self.cost_magnitude = np.abs(self.cost0) + np.abs(self.cost1) @ qmax
        row_len = np.diff(chain.indptr).astype(float)
        # a row value sums row_len * (1 + k + m) products and k + m + 2 more terms: each sum's
        # rounding, and each entry's own rounding from its exact value, within gamma of the magnitudes
        self.gamma = (row_len * (1 + k + m) + k + m + 8) * EPS * 1.01
        self.goal = am.goal[chain.states].astype(float)
        self.start = chain.start

    # -- the operator ---------------------------------------------------------------------------

    def values(self, V: np.ndarray, objective: str) -> np.ndarray:
        """Every live state's row value under V at every corner (n x corners; float)."""
        n, k = self.n, self.k
        parts = self.stacked @ V
        base = parts[:n]
        G = parts[n : n * (1 + k)].reshape(k, n).T
        out = base[:, None] + G @ self.corners.T
        if self.m:
            Hv = parts[n * (1 + k) :].reshape(self.m, n).T
            out = out + Hv @ self.mono.T
        if objective == "cost":
            out = out + (self.cost0[:, None] + self.cost1 @ self.corners.T)
        elif objective == "steps":
            out = out + 1.0
        return out

    def error(self, V: np.ndarray, objective: str) -> np.ndarray:
        """A bound of the rounding of every corner's row value under V (per state)."""
        mag = self.magnitude @ np.abs(V)
        if objective == "cost":
            mag = mag + self.cost_magnitude
        elif objective == "steps":
            mag = mag + 1.0
        return self.gamma * mag + TINY

    def fixed(self, objective: str) -> np.ndarray:
        """The values at done states (goal 1 for safety, else 0)."""
        return self.goal.copy() if objective == "safety" else np.zeros(self.n)

    # -- nature's policy iteration (not trusted) ----------------------------------------------

    def solve(self, objective: str, start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int]:
        """Nature's optimal corner per state (minimising safety, maximising cost and steps) and the
        chain's values there, by policy iteration from ``start`` (a corner index per chain state);
        (values, corners, rounds). Values may be inaccurate: the caller certifies them."""
        maximise = objective != "safety"
        live = np.flatnonzero(self.live)
        sigma = np.zeros(self.n, dtype=np.int64) if start is None else np.asarray(start, dtype=np.int64).copy()
        V = self.fixed(objective)
        for rounds in range(1, MAX_ROUNDS + 1):
            V = self._evaluate(objective, sigma, live)
            vals = self.values(V, objective)
            mine = vals[np.arange(self.n), sigma]
            best = vals.argmax(axis=1) if maximise else vals.argmin(axis=1)
            top = vals[np.arange(self.n), best]
            scale = 1e-13 * np.maximum(1.0, np.abs(top))
            better = self.live & ((top > mine + scale) if maximise else (top < mine - scale))
            if not better.any():
                return V, sigma, rounds
            sigma = np.where(better, best, sigma)
        return V, sigma, MAX_ROUNDS

    def _evaluate(self, objective: str, sigma: np.ndarray, live: np.ndarray) -> np.ndarray:
        n, k = self.n, self.k
        q = self.corners[sigma]  # n x k
        owner = np.repeat(np.arange(n), np.diff(self.chain.indptr))
        data = self.parts[0] + sum(self.parts[1 + j] * q[owner, j] for j in range(k))
        for j in range(self.m):
            data = data + self.parts[1 + k + j] * self.mono[sigma][owner, j]
        P = sp.csr_matrix((data, self.chain.indices, self.chain.indptr), shape=(n, n))
        V = self.fixed(objective)
        if objective == "safety":
            b = P @ self.goal
        elif objective == "cost":
            b = self.cost0 + (self.cost1 * q).sum(axis=1)
        else:
            b = np.ones(n)
        if len(live):
            A = sp.csc_matrix(sp.identity(len(live)) - P[live][:, live])
            x = np.atleast_1d(spsolve(A, b[live]))
            V[live] = x
        return V


def reply(values: np.ndarray, objective: str) -> np.ndarray:
    """Nature's best reply per state (float): least safety, greatest cost and steps."""
    return values.min(axis=1) if objective == "safety" else values.max(axis=1)


def check(rc: RobustChain, V: np.ndarray, objective: str, *, upper: bool) -> bool:
    """Does V satisfy F(V) <= V (``upper``) or F(V) >= V at every live state of the chain, in exact
    arithmetic? F's float value is moved by its rounding bound against the inequality; done states
    must hold their fixed values. Independent of how V was found."""
    if not np.all(np.isfinite(V)) or np.any(V < 0):
        return False
    done = rc.done
    if not np.array_equal(V[done], rc.fixed(objective)[done]):
        return False
    f = reply(rc.values(V, objective), objective)
    err = rc.error(V, objective)
    live = rc.live
    if upper:
        # safety: where V is 1 the exact F(V) <= 1 holds anyway (V <= 1, every row sums to 1)
        trivial = (V >= 1.0) & np.all(V <= 1.0) if objective == "safety" else np.zeros(len(V), bool)
        return bool(np.all(((f + err <= V) | trivial)[live]))
    # where V is 0 the exact F(V) >= 0 holds anyway (entries, costs and V >= 0)
    return bool(np.all(((f - err >= V) | (V == 0.0))[live]))


@dataclass
class Proven:
    """A plan's robust value from its start, certified: value and bounds of the rectangular worst
    case (a lower bound of min over B of the true safety, an upper bound of the true cost's max)."""

    value: float
    lower: float
    upper: float
    corners: np.ndarray  # nature's corner per chain state (the next step's start)
    rounds: int


def steps_bound(rc: RobustChain, start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """T with 1 + max_q P_q T <= T at every live state (checked), and nature's corners for it; None
    when no candidate passes."""
    t, sigma, _ = rc.solve("steps", start)
    if not np.all(np.isfinite(t)):
        return None
    for eta in (1e-9, 1e-6, 1e-3):
        T = np.where(rc.live, t * (1.0 + eta) + eta, 0.0)
        if check(rc, T, "steps", upper=True):
            return T, sigma
    return None


def prove(
    rc: RobustChain, objective: str, T: np.ndarray, precision: float, start: np.ndarray | None = None
) -> Proven | None:
    """The plan's robust value of ``objective`` (safety or cost) from the chain's start, certified
    (module docstring); None when the certificate does not pass, or passes only with bounds wider
    than ``precision`` (relative) at the start -- an ill-conditioned chain (nature can keep it going
    for ~1/precision steps), where parameter lifting's bounds are the better ones."""
    x, sigma, rounds = rc.solve(objective, start)
    if not np.all(np.isfinite(x)):
        return None
    x = np.where(rc.live, np.maximum(x, 0.0), rc.fixed(objective))
    if objective == "safety":
        x = np.where(rc.live, np.minimum(x, 1.0), x)
    f = reply(rc.values(x, objective), objective)
    residual = float(np.max(np.abs(f - x)[rc.live], initial=0.0)) + float(
        np.max(rc.error(x, objective)[rc.live], initial=0.0)
    )
    for k in SLACK_TRIES:
        d = k * residual + TINY
        lower = np.where(rc.live, np.maximum(x - d * T, 0.0), x)
        upper = np.where(rc.live, x + d * T, x)
        if objective == "safety":
            upper = np.where(rc.live, np.minimum(upper, 1.0), upper)
        if check(rc, lower, objective, upper=False) and check(rc, upper, objective, upper=True):
            s = rc.start
            if upper[s] - lower[s] > precision * max(abs(float(x[s])), 1e-12):
                return None
            return Proven(float(x[s]), float(lower[s]), float(upper[s]), sigma, rounds)
    return None
