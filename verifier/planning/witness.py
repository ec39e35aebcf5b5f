"""The witness of a violated safety verdict: a critical subsystem, checked by Storm on its own.

Let W be a set of states holding the start, and M|W the model restricted to W: the states of W with
their own transitions, every transition that leaves W redirected to one extra *sink* state labelled
goal (so it counts as safe). A path of M|W that never enters the sink is a path of M with the same
probability, and an unsafe path of M|W -- one that violates P[!crash U goal], by reaching crash
before goal or by never reaching goal -- never enters the sink, so it is an unsafe path of M. Hence
the unsafe probability of M|W is at most that of M, for every scheduler (a scheduler of M|W is one
of M on the paths that stay in W):

* scope "scheduler": W a set of states of the reported scheduler's chain; if Storm proves
  P[!crash U goal] < p on the chain restricted to W, the scheduler's safety in the model is < p;
* scope "every scheduler": W a set of states of the MDP (every choice kept); if Storm proves
  Pmax[!crash U goal] < p on the sub-MDP, no scheduler of the model reaches p.

:func:`check_witness` builds M|W from the model's arrays and checks it with Storm, nothing else
(the sub-model alone); :func:`find_witness` grows W greedily -- for a scheduler, its chain's states
ranked by the unsafe mass that flows through them, the smallest prefix that scipy finds unsafe
enough, confirmed by Storm; for every scheduler (where any choice may lead out of W, into the safe
sink), the states within n steps of the start, for the least n that Storm confirms.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import shortest_path

from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.graph import can_reach
from twinguard.verifier.storm import ModelArrays

from . import solve
from ._chain import PolicyChain
from .checker import Checker

SCHEDULER, EVERY = "scheduler", "every scheduler"
MARGIN = 1e-5  # the scipy probe aims this far (absolutely, at most half the gap) below p


def restrict(matrix: sp.csr_matrix, groups: np.ndarray, keep: np.ndarray, start: int):
    """The rows of the states in ``keep`` (bool[S]) with every column outside it summed into a sink
    (the last state, a self-loop): (matrix, row groups, new -> old state, the start first)."""
    keep = keep.copy()
    keep[start] = True
    order = np.concatenate([[start], np.flatnonzero(keep & (np.arange(keep.size) != start))]).astype(np.int64)
    n = len(order)
    pos = np.full(keep.size, n, dtype=np.int64)  # outside: the sink
    pos[order] = np.arange(n)
    counts = np.diff(groups)[order]
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rows = np.repeat(groups[order], counts) + np.arange(int(counts.sum())) - np.repeat(starts, counts)
    sub = sp.csr_matrix(matrix[rows]).tocoo()
    R = len(rows)
    M = sp.csr_matrix(
        (np.append(sub.data, 1.0), (np.append(sub.row, R), np.append(pos[sub.col], n))), shape=(R + 1, n + 1)
    )
    return M, np.concatenate([[0], np.cumsum(np.append(counts, 1))]).astype(np.int64), order


def _sub_labels(order: np.ndarray, goal: np.ndarray, crash: np.ndarray, spec) -> dict:
    return {
        spec.goal: np.append(goal[order], True),  # the sink counts as safe
        spec.crash: np.append(crash[order] & ~goal[order], False),
    }


def check_witness(
    arrays: ModelArrays,
    states: np.ndarray,
    start: int,
    checker: Checker,
    threshold: float,
    probs: np.ndarray | None = None,
) -> tuple[bool, Bounds, int]:
    """Storm's check of a witness on the sub-model alone: (confirmed, the sub-model's safety -- the
    scheduler's, or Pmax where ``probs`` is None --, its number of states with the sink).
    ``states``: model state indices; ``probs``: the scheduler (a probability per choice)."""
    spec = checker.spec
    keep = np.zeros(arrays.n_states, dtype=bool)
    keep[np.asarray(states, dtype=np.int64)] = True
    matrix, groups = arrays.matrix, arrays.groups
    if probs is not None:  # the scheduler's chain: one row per state
        S = arrays.n_states
        matrix = (sp.csr_matrix((probs, np.arange(len(probs)), groups), shape=(S, len(probs))) @ matrix).tocsr()
        groups = np.arange(S + 1, dtype=np.int64)
    M, g, order = restrict(matrix, groups, keep, start)
    labels = _sub_labels(order, arrays.labels[spec.goal], arrays.labels[spec.crash], spec)
    model = storm.model_of(M, g, labels, 0)
    chain = probs is not None
    safety = checker.safety(model, dtmc=chain, stopping=checker.stops(model))
    return bool(safety.upper < threshold), safety, len(order) + 1


def _probe_unsafe(chain: PolicyChain, keep: np.ndarray) -> float:
    """scipy's unsafe probability of the chain restricted to ``keep`` (chain states): fast, unproven."""
    M, _, order = restrict(chain.P, np.arange(chain.n + 1), keep, 0)
    goal = np.append(chain.goal[order], True)
    crash = np.append(chain.crash[order], False)
    return 1.0 - float(solve.reach_probability(M, goal, crash)[0])


def _ranking(chain: PolicyChain) -> np.ndarray:
    """Chain states by the unsafe mass that flows through them, most first (goal states, which the
    sink replaces, left out): expected visits x unsafe probability for the transient states; the
    probability of entering it for a crash state; the stuck states (that reach neither goal nor
    crash) together, with the probability of getting stuck."""
    P, n = chain.P, chain.n
    ends = chain.goal | chain.crash
    stuck = ~can_reach(P, ends, np.ones(n, dtype=bool))
    transient = ~ends & ~stuck
    safe = solve.reach_probability(P, chain.goal, chain.crash)
    idx = np.flatnonzero(transient)
    visits = np.zeros(n)
    if idx.size:
        A = sp.identity(idx.size, format="csc") - P[idx][:, idx].T.tocsc()
        e = (idx == 0).astype(float)
        visits[idx] = np.atleast_1d(spla.spsolve(A, e)) if idx.size > 1 else e / A.toarray()[0, 0]
    inflow = np.asarray(P[idx].T @ visits[idx]).ravel()
    inflow[0] += 1.0  # the start is entered once (it may itself be stuck)
    score = np.where(transient, visits * np.clip(1.0 - safe, 0.0, 1.0), inflow)
    score[stuck] = inflow[stuck].sum()
    score[chain.goal] = 0.0
    score[0] = np.inf
    ranked = np.lexsort((np.arange(n), -score))
    return ranked[score[ranked] > 0]


def _scheduler_witness(chain: PolicyChain, checker: Checker, threshold: float) -> dict:
    """The smallest prefix of the ranking that scipy finds unsafe enough, grown until Storm confirms."""
    ranked = _ranking(chain)
    full = _probe_unsafe(chain, np.ones(chain.n, dtype=bool))
    aim = (1.0 - threshold) + min(MARGIN, max(0.0, full - (1.0 - threshold)) / 2)

    def keep_of(m: int) -> np.ndarray:
        keep = np.zeros(chain.n, dtype=bool)
        keep[ranked[:m]] = True
        return keep

    lo, hi = 1, len(ranked)
    while lo < hi:  # the unsafe mass grows with the set: the smallest prefix reaching the aim
        mid = (lo + hi) // 2
        if _probe_unsafe(chain, keep_of(mid)) >= aim:
            hi = mid
        else:
            lo = mid + 1
    m, checks = lo, 0
    while True:
        checks += 1
        states = chain.order[keep_of(m)]
        confirmed, safety, size = check_witness(
            chain.arrays, states, int(chain.order[0]), checker, threshold, probs=chain.probs
        )
        if confirmed or m > len(ranked):
            return _witness(SCHEDULER, states, confirmed, safety, size, checks, chain.n)
        if m == len(ranked):  # the ranking exhausted: every state of the chain but the goal states
            ranked = np.concatenate([ranked, np.setdiff1d(np.flatnonzero(~chain.goal), ranked)])
            m = len(ranked) + 1
        else:
            m = min(len(ranked), int(m * 1.25) + 1)


def _every_witness(arrays: ModelArrays, start: int, checker: Checker, threshold: float) -> dict:
    """The states within n steps of the start under any choices, for the least n at which Storm
    proves Pmax < p on the sub-MDP (a larger n only removes ways out, so the search bisects on n);
    goal states are left out (the sink stands in for them)."""
    T, S = arrays.matrix, arrays.n_states
    coo = T.tocoo()
    anything = sp.csr_matrix((np.ones(T.nnz), (arrays.state_of_choice[coo.row], coo.col)), shape=(S, S))
    depth = shortest_path(anything, indices=int(start), unweighted=True)
    goal = arrays.labels[checker.spec.goal]
    finite = np.isfinite(depth)
    layers = np.unique(depth[finite]).astype(np.int64)

    def keep_of(n: int) -> np.ndarray:
        return finite & (depth <= n) & ~goal

    checks: dict[int, tuple] = {}

    def check(i: int) -> tuple:
        if i not in checks:
            checks[i] = check_witness(arrays, np.flatnonzero(keep_of(int(layers[i]))), start, checker, threshold)
        return checks[i]

    lo, hi = 0, len(layers) - 1
    while lo < hi:  # the least depth whose sub-MDP Storm proves below p
        mid = (lo + hi) // 2
        if check(mid)[0]:
            hi = mid
        else:
            lo = mid + 1
    confirmed, safety, size = check(lo)
    out = _witness(
        EVERY, np.flatnonzero(keep_of(int(layers[lo]))), confirmed, safety, size, len(checks), int(finite.sum())
    )
    out["depth"] = int(layers[lo])
    return out


def _witness(scope: str, states: np.ndarray, confirmed: bool, safety: Bounds, size: int, checks: int, of: int) -> dict:
    return {
        "scope": scope,
        "_states": np.asarray(states, dtype=np.int64),
        "confirmed": confirmed,
        "safety": safety,
        "submodel_states": size,
        "checks": checks,
        "universe": of,
    }


def find_witness(chain: PolicyChain, checker: Checker, threshold: float, *, every: ModelArrays | None = None) -> dict:
    """A witness of scope "scheduler" for ``chain``'s own scheduler, or of scope "every scheduler"
    on the model whose arrays are ``every``."""
    if every is None:
        return _scheduler_witness(chain, checker, threshold)
    return _every_witness(every, int(chain.order[0]), checker, threshold)
