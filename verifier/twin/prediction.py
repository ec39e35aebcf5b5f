"""Prediction in digital space (the paper, section 4.6): propagate the digital state's distribution
over the coming steps under the current policy.

The policy is the min expected cost scheduler of the mission MDP instantiated at the given q. It
chooses manoeuvres by position *and* damage, so the exact prediction runs on the scheduler's
induced Markov chain, one mission step (manoeuvre + panel-2 sub-step) at a time, and marginalises
the position out. The paper's network needs a policy p(U_t | D_t): it is the chain's own
pi_t(u | d) = P_t(class u, damage d) / P_t(d), time-varying, with an "idle" class (q = 0) once the
mission has ended. With it, the network's prediction (numpy, or pgmpy's variable elimination with
``engine="pgmpy"``) equals the chain's damage marginal exactly -- except after a wing failure,
where the MDP stops the mission before panel 2's sub-step while the network still lets panel 2
advance (the difference is bounded by the failure probability; both are reported).

The result is data (a JSON-ready dict, schema :data:`twinguard.verifier.core.schemas.PREDICTION`); this
module writes ``prediction.json`` and draws nothing. The only module of the twin that needs Storm
(through :mod:`twinguard.verifier.storm` and :mod:`twinguard.verifier.planning`).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from twinguard.generator import Scenario, write_model
from twinguard.generator.scenario import Damage
from twinguard.verifier import storm
from twinguard.verifier.core import contract, schemas
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.files import write_text
from twinguard.verifier.core.options import DEFAULT_MAX_STATES, DEFAULT_PRECISION, ENGINES
from twinguard.verifier.core.tolerances import STOCHASTIC
from twinguard.verifier.planning import Checker, Spec

from .network import Prediction, predict
from .pgmpy_network import pgmpy_predict

__all__ = ["IDLE", "parse_belief", "predict_mission", "prediction_document", "write_prediction"]

IDLE = "idle"  # the class of every state where no manoeuvre is flown (q = 0)
POLICY = "min expected cost scheduler at q (induced chain, position marginalised)"


def parse_belief(items: list[tuple[int, int, float]] | None, scenario: Scenario) -> dict[tuple[int, int], float]:
    """{(i1, i2): probability}; default: the scenario's initial damage for sure."""
    if not items:
        i1, i2 = scenario.damage.initial
        return {(i1, i2): 1.0}
    out: dict[tuple[int, int], float] = {}
    fl = scenario.damage.failure_level
    for i1, i2, p in items:
        if not (0 <= i1 < fl and 0 <= i2 < fl):
            raise UsageError(f"--belief {i1},{i2}: damage levels must lie in 0..{fl - 1}")
        if not 0 <= p <= 1:
            raise UsageError(f"--belief {i1},{i2}={p}: not a probability")
        out[(i1, i2)] = out.get((i1, i2), 0.0) + p
    total = sum(out.values())
    if abs(total - 1.0) > STOCHASTIC:
        raise UsageError(f"the --belief probabilities sum to {total:.12g}, not 1")
    return out


@dataclasses.dataclass
class _Chain:
    """The min-cost scheduler's induced chain, one mission step per transition."""

    step: sp.csr_matrix  # states x states
    classes: list[str]  # the parameters, then IDLE
    cls: np.ndarray  # int[states]: the class flown in each state
    d_of: np.ndarray  # int[states]: the flat damage state d = levels * z1 + z2
    x0: np.ndarray  # float[states]: the belief spread over the model's states


def _instantiate(scenario: Scenario, q: dict[str, float], belief, work_dir: Path):
    """Render and build the mission model from the belief's lowest damage; instantiate it at q."""
    low = (min(k[0] for k in belief), min(k[1] for k in belief))
    # the model's states start at the lowest damage the belief allows (damage never decreases)
    scen = dataclasses.replace(scenario, damage=Damage(initial=low, failure_level=scenario.damage.failure_level))
    prism, _ = write_model(scen, work_dir)
    built = storm.build(prism, stochastic_by_construction=True)
    missing = sorted(set(built.parameters) - set(q))
    if missing:
        raise UsageError(f"no value for {', '.join(missing)}", hint="give --q-gen/--q-agg or --param NAME=Q")
    q = {k: float(q[k]) for k in built.parameters}
    built.check_valuation(q)
    if not built.same_structure(q):
        raise UsageError("prediction needs q strictly inside (0, 1)")
    return built, built.instantiate(q, keep_structure=False), q


def _action_classes(actions: list, done: np.ndarray, scenario: Scenario, classes: list[str]) -> np.ndarray:
    """The class index of the manoeuvre chosen in every state (IDLE where none is flown), from the
    scenario's exact action table."""
    table = scenario.actions()
    cls = np.full(len(actions), len(classes) - 1)
    for s, a in enumerate(actions):
        if done[s] or a is None or a in contract.NOT_DECISIONS:
            continue
        if a not in table:
            raise UsageError(
                f"action {a!r} is not a manoeuvre of the scenario",
                hint=f"the scenario's actions: {', '.join(sorted(table))}",
            )
        cls[s] = classes.index(table[a]["parameter"])
    return cls


def _induced_chain(built, mdp, scenario: Scenario, belief, levels: int, precision: float) -> _Chain:
    sched = Checker(built.program, Spec(), precision).scheduler(mdp, "min_cost")
    ex = storm.export_arrays(mdp, labels=(contract.DONE,))
    S = ex.n_states
    chosen = ex.groups[:-1] + storm.scheduler_choices(sched, S)
    P = ex.matrix[chosen].tocsr()  # the induced chain, sub-steps included
    actions = [ex.action_of(int(c)) for c in chosen]
    wear = np.array([a == contract.WEAR for a in actions])
    # one mission step = a decision state's row, then the sub-step of the state it leads to
    E = sp.diags(wear.astype(float)) @ P + sp.diags((~wear).astype(float))
    # the manoeuvre classes: the parameters of the paper's model; a state-dependent class is one
    # class whatever the number of its parameters
    classes = (
        list(built.parameters)
        if not scenario.state_dependent
        else list(dict.fromkeys(m.parameter for m in scenario.flown_manoeuvres()))
    ) + [IDLE]
    cls = _action_classes(actions, ex.labels[contract.DONE], scenario, classes)
    table = built.state_table()
    z1, z2 = (built.variables.index(v) for v in contract.DAMAGE)
    x0 = np.zeros(S)
    init = built.valuation_of(int(np.flatnonzero(ex.initial)[0]))
    for (i1, i2), p in belief.items():
        state = {**init, contract.DAMAGE[0]: i1, contract.DAMAGE[1]: i2}
        x0[built.state_index(state, what="the belief's state")] += p
    return _Chain((P @ E).tocsr(), classes, cls, levels * table[:, z1] + table[:, z2], x0)


def _propagate(chain: _Chain, n: int, horizon: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """The chain's damage marginals p_t(d), t = 0..horizon, and its policy pi_t(u | d), t < horizon."""
    k = len(chain.classes)
    x = chain.x0
    exact = np.zeros((horizon + 1, n))
    pis = []
    for t in range(horizon + 1):
        exact[t] = np.bincount(chain.d_of, weights=x, minlength=n)
        if t == horizon:
            break
        joint = np.zeros((k, n))
        np.add.at(joint, (chain.cls, chain.d_of), x)
        pd = joint.sum(axis=0)
        pi = np.where(pd > 0, joint / np.where(pd > 0, pd, 1.0), 0.0)
        pi[k - 1, pd == 0] = 1.0  # unreachable damage: any policy, say idle
        pis.append(pi)
        x = chain.step.T @ x
    return exact, pis


def _network_marginals(
    p0, qs: dict[str, float], pis: list[np.ndarray], horizon: int, engine: str, rates: dict | None = None
) -> np.ndarray:
    if engine == "pgmpy":
        if rates:
            raise UsageError(
                "the pgmpy engine predicts state-invariant damage only",
                hint="use the default engine (numpy) for a scenario with bands or growth",
            )
        return pgmpy_predict(p0, qs, pis, horizon)
    return predict(p0, qs, pis, horizon, rates=rates).marginals


def _class_rates(scenario: Scenario, q: dict[str, float], classes: list[str]) -> tuple[dict, dict]:
    """The network's rate of every class (q) and, for state-dependent classes, per level."""
    if not scenario.state_dependent:
        return {**q, IDLE: 0.0}, {}
    qs, rates = {}, {}
    for c in classes[:-1]:
        law = scenario.law(c)
        per_level = [f * q.get(p, 0.0) for p, f in zip(law.parameters, law.factors)]
        qs[c], rates[c] = per_level[0], per_level
    return {**qs, IDLE: 0.0}, rates


def predict_mission(
    scenario: Scenario,
    q: dict[str, float],
    belief: dict[tuple[int, int], float],
    horizon: int,
    work_dir: Path,
    *,
    precision: float = DEFAULT_PRECISION,
    engine: str = "numpy",
    max_states: int = DEFAULT_MAX_STATES,
) -> dict:
    """The predicted damage distributions of ``scenario`` over ``horizon`` steps from ``belief``
    under the min-cost policy at ``q``, as a JSON-ready dict (the document of prediction.json
    without its ``times``/``selected``). ``engine`` computes the network's marginals: "numpy"
    (default) or "pgmpy" (exact variable elimination, slow; then recorded as ``engine``)."""
    if horizon < 0:
        raise UsageError(f"--horizon must be >= 0, got {horizon}")
    if engine not in ENGINES:
        raise UsageError(f"unknown prediction engine {engine!r}", hint=f"use one of {', '.join(ENGINES)}")
    scenario.check_size(max_states)
    t0 = time.perf_counter()
    built, mdp, q = _instantiate(scenario, q, belief, work_dir)
    levels = scenario.damage.failure_level + 1
    chain = _induced_chain(built, mdp, scenario, belief, levels, precision)
    exact, pis = _propagate(chain, levels * levels, horizon)
    qs, rates = _class_rates(scenario, q, chain.classes)
    dbn = _network_marginals(exact[0], qs, pis, horizon, engine, rates)
    seconds = time.perf_counter() - t0
    pred = Prediction(exact, levels)
    return {
        "schema": schemas.PREDICTION,
        "scenario": scenario.name,
        "q": q,
        "horizon": horizon,
        "belief": [[i1, i2, p] for (i1, i2), p in sorted(belief.items())],
        "levels": levels,
        "policy": POLICY,
        "marginals": exact.tolist(),
        "network_marginals": dbn.tolist(),
        **({"engine": engine} if engine != "numpy" else {}),
        "max_network_difference": float(np.abs(dbn - exact).sum(axis=1).max()),
        "expected_level": pred.expected_level.tolist(),
        "failure_probability": pred.failure_probability.tolist(),
        "policy_by_step": [pi.tolist() for pi in pis],
        "classes": chain.classes,
        "model": built.size,
        "seconds": seconds,
    }


def prediction_document(result: dict, times: list[int]) -> dict:
    """The prediction.json document: the result with the chosen ``times`` and their marginals."""
    bad = [t for t in times if not 0 <= t <= result["horizon"]]
    if bad:
        raise UsageError(f"--times {bad} lie outside 0..{result['horizon']}")
    return {**result, "times": list(times), "selected": {str(t): result["marginals"][t] for t in times}}


def write_prediction(result: dict, out_dir: Path, times: list[int]) -> Path:
    """Write ``out_dir/prediction.json`` (compact JSON, one line; atomically, never through a
    symbolic link) and return its path."""
    doc = prediction_document(result, times)
    return write_text(Path(out_dir) / "prediction.json", json.dumps(doc, separators=(",", ":")) + "\n")
