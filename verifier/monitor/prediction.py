"""Prediction for a PRISM model's twin (``twinguard predict MODEL.prism``): the distribution of the
variables you name over the coming mission steps, under the current policy.

The policy is the min expected cost scheduler of the model instantiated at q (the estimates of the
parameters' priors or posteriors, the fixed ones substituted) -- what ``predict`` uses for a
scenario. Its induced chain is taken one mission *step* at a time (:mod:`.steps`: a decision,
then every sub-step until the next state that is not one), from the mission's start
(``--from-state``). Done states (goal, crash, done) keep their probability. For every step t =
0..horizon the result holds, exactly (sums and products of the chain's probabilities, no sampling):

* ``distributions``: per named variable, the probability of each of its values;
* ``expected``: each named variable's expected value;
* ``status``: the probabilities of goal, crash, done (ended otherwise) and flying;
* ``expected_trials``: per learned parameter, the expected number of its successes and failures
  observed by step t (the trials :meth:`StepRule.trials <.steps.StepRule.trials>` reads off each
  step: what the mission will learn from, in expectation).

The result is data (schema :data:`twinguard.verifier.core.schemas.MODEL_PREDICTION`); the command
writes it as prediction.json.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp

from twinguard.verifier import storm
from twinguard.verifier.core import schemas
from twinguard.verifier.core.errors import UsageError

from .model import MissionModel

__all__ = ["MODEL_POLICY", "predict_model"]

MODEL_POLICY = "min expected cost scheduler at q (induced chain, one mission step at a time)"


def predict_model(
    mm: MissionModel, q: dict[str, float], variables: Sequence[str] | None, horizon: int
) -> dict[str, Any]:
    """The prediction of ``mm``'s mission (module docstring) over ``horizon`` steps from its start,
    at the parameter values ``q``, of ``variables`` (None or empty: every variable of the model)."""
    if horizon < 0:
        raise UsageError(f"--horizon must be >= 0, got {horizon}")
    names = list(dict.fromkeys(variables or mm.variables))
    unknown = [v for v in names if v not in mm.variables]
    if unknown:
        raise UsageError(
            f"--variables {', '.join(unknown)}: not a variable of the model",
            hint=f"variables: {', '.join(mm.variables)}",
        )
    missing = [p for p in mm.parameters if p not in q]
    if missing:
        raise UsageError(
            f"no value for {', '.join(missing)}", hint="give a prior with --posterior or a value with --param"
        )
    q = {p: float(q[p]) for p in mm.parameters}
    edge = sorted(p for p, v in q.items() if not 0.0 < v < 1.0)
    if edge:
        raise UsageError(
            f"prediction needs q strictly inside (0, 1); {', '.join(f'{p}={q[p]:g}' for p in edge)}",
            hint="q = 0 or 1 removes transitions of the model; give a value inside (0, 1)",
        )
    mm.built.check_valuation(q)
    t0 = time.perf_counter()
    mdp = mm.built.instantiate(q, keep_structure=True)
    ex = storm.export_arrays(mdp)
    chosen = ex.groups[:-1] + storm.scheduler_choices(mm.checker.scheduler(mdp, "min_cost"), ex.n_states)
    step = _step_matrix(mm, ex.matrix[chosen].tocsr())
    x = np.zeros(ex.n_states)
    x[mm.init] = 1.0
    reach = _reachable(step, mm.init)
    succ, fail = _trial_rates(mm, step, chosen, reach)
    cols = [mm.variables.index(v) for v in names]
    values = {v: sorted({int(mm.table[s, c]) for s in reach}) for v, c in zip(names, cols)}
    where = {v: np.searchsorted(values[v], mm.table[:, c]) for v, c in zip(names, cols)}
    dist: dict[str, list[list[float]]] = {v: [] for v in names}
    expected: dict[str, list[float]] = {v: [] for v in names}
    status: dict[str, list[float]] = {k: [] for k in ("goal", "crash", "done", "flying")}
    trials = {p: {"successes": [0.0], "failures": [0.0]} for p in mm.parameters}
    for t in range(horizon + 1):
        for v, c in zip(names, cols):
            on = x[reach]
            dist[v].append(np.bincount(where[v][reach], weights=on, minlength=len(values[v])).tolist())
            expected[v].append(float(on @ mm.table[reach, c]))
        status["goal"].append(float(x[mm.goal].sum()))
        status["crash"].append(float(x[mm.crash & ~mm.goal].sum()))
        status["done"].append(float(x[mm.done & ~mm.goal & ~mm.crash].sum()))
        status["flying"].append(float(x[~mm.done].sum()))
        if t == horizon:
            break
        for i, p in enumerate(mm.parameters):
            trials[p]["successes"].append(trials[p]["successes"][-1] + float(x @ succ[:, i]))
            trials[p]["failures"].append(trials[p]["failures"][-1] + float(x @ fail[:, i]))
        x = step.T @ x
    return {
        "schema": schemas.MODEL_PREDICTION,
        "model": mm.scenario.name,
        "prism": str(mm.prism),
        "q": q,
        "horizon": horizon,
        "start": mm.valuation(mm.init),
        "policy": MODEL_POLICY,
        "variables": names,
        "values": values,
        "distributions": dist,
        "expected": expected,
        "status": status,
        "expected_trials": trials,
        "size": mm.size,
        "seconds": time.perf_counter() - t0,
    }


def _step_matrix(mm: MissionModel, P: sp.csr_matrix) -> sp.csr_matrix:
    """One mission step of the induced chain ``P`` (states x states): from each state that is not
    a sub-step, through sub-steps to the next that is not one; a done state stays where it is.
    Terminates: sub-steps cannot loop (:class:`.steps.StepRule` refuses a model where they can)."""
    n = P.shape[0]
    stay = sp.diags(mm.done.astype(float))
    P = (sp.diags((~mm.done).astype(float)) @ P + stay).tocsr()
    into = sp.diags(mm.intermediate.astype(float))
    outof = sp.diags((~mm.intermediate).astype(float))
    total = P @ outof
    cur = (P @ into).tocsr()
    for _ in range(n + 1):
        if cur.nnz == 0:
            break
        cur = (cur @ P).tocsr()
        total = total + cur @ outof
        cur = (cur @ into).tocsr()
        cur.eliminate_zeros()
    return sp.csr_matrix(total)


def _reachable(step: sp.csr_matrix, init: int) -> np.ndarray:
    """The states the chain can be in after some number of steps from ``init`` (sorted indices)."""
    seen = np.zeros(step.shape[0], dtype=bool)
    seen[init] = True
    frontier = [init]
    while frontier:
        nxt = []
        for s in frontier:
            for s2 in step.indices[step.indptr[s] : step.indptr[s + 1]]:
                if not seen[s2]:
                    seen[s2] = True
                    nxt.append(int(s2))
        frontier = nxt
    return np.flatnonzero(seen)


def _trial_rates(
    mm: MissionModel, step: sp.csr_matrix, chosen: np.ndarray, reach: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per state and parameter, the expected successes and failures of the next step's trials."""
    k = len(mm.parameters)
    succ, fail = np.zeros((step.shape[0], k)), np.zeros((step.shape[0], k))
    col = {p: i for i, p in enumerate(mm.parameters)}
    for s in reach:
        if mm.done[s]:
            continue
        lo, hi = step.indptr[s], step.indptr[s + 1]
        for s2, w in zip(step.indices[lo:hi], step.data[lo:hi]):
            for tr in mm.trials(int(chosen[s]), int(s2)):
                (succ if tr.y else fail)[s, col[tr.parameter]] += w
    return succ, fail
