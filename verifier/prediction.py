"""Prediction in digital space (the paper, section 4.6): propagate the digital state's distribution
over the coming steps under the current policy.

The policy is the min expected cost scheduler of the mission MDP instantiated at the given q. It
chooses manoeuvres by position *and* damage, so the exact prediction runs on the scheduler's
induced Markov chain, one mission step (manoeuvre + panel-2 sub-step) at a time, and marginalises
the position out. The paper's network needs a policy p(U_t | D_t): it is the chain's own
pi_t(u | d) = P_t(class u, damage d) / P_t(d), time-varying, with an "idle" class (q = 0) once the
mission has ended. With it, the network's prediction (numpy, and pgmpy's variable elimination)
equals the chain's damage marginal exactly -- except after a wing failure, where the MDP stops the
mission before panel 2's sub-step while the network still lets panel 2 advance (the difference is
bounded by the failure probability; both are reported).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from generator import Scenario, write_model
from generator.errors import UsageError
from generator.scenario import Damage

from . import explicit, twin
from .analysis import Checker, Spec
from .model import build

SCHEMA = "twinguard.prediction/1"
IDLE = "idle"


def parse_belief(items: list[tuple[int, int, float]] | None, scenario: Scenario) -> dict[tuple[int, int], float]:
    """{(i1, i2): probability}; default: the scenario's initial damage for sure."""
    if not items:
        return {tuple(scenario.damage.initial): 1.0}
    out: dict[tuple[int, int], float] = {}
    fl = scenario.damage.failure_level
    for i1, i2, p in items:
        if not (0 <= i1 < fl and 0 <= i2 < fl):
            raise UsageError(f"--belief {i1},{i2}: damage levels must lie in 0..{fl - 1}")
        if not 0 <= p <= 1:
            raise UsageError(f"--belief {i1},{i2}={p}: not a probability")
        out[(i1, i2)] = out.get((i1, i2), 0.0) + p
    total = sum(out.values())
    if abs(total - 1.0) > 1e-9:
        raise UsageError(f"the --belief probabilities sum to {total:.12g}, not 1")
    return out


def predict_mission(scenario: Scenario, q: dict[str, float], belief: dict[tuple[int, int], float], horizon: int,
                    work_dir: Path, *, precision: float = 1e-6) -> dict:
    if horizon < 0:
        raise UsageError(f"--horizon must be >= 0, got {horizon}")
    t0 = time.perf_counter()
    low = (min(k[0] for k in belief), min(k[1] for k in belief))
    # the model's states start at the lowest damage the belief allows (damage never decreases)
    scen = dataclasses.replace(scenario, damage=Damage(initial=low, failure_level=scenario.damage.failure_level))
    prism, _ = write_model(scen, work_dir)
    built = build(prism, stochastic_by_construction=True)
    missing = sorted(set(built.parameters) - set(q))
    if missing:
        raise UsageError(f"no value for {', '.join(missing)}", hint="give --q-gen/--q-agg or --param NAME=Q")
    q = {k: float(q[k]) for k in built.parameters}
    mdp = built.instantiate(q, keep_structure=False)
    if not built.same_structure(q):
        raise UsageError("prediction needs q strictly inside (0, 1)")
    checker = Checker(built.program, Spec(), precision)
    sched = checker._scheduler(mdp, "min_cost")
    ex = explicit.export(mdp, labels=("done",))
    S = ex.n_states
    table = built.state_table()
    var = built.variables
    z1, z2 = var.index("z1"), var.index("z2")
    levels = scenario.damage.failure_level + 1
    chosen = np.array([ex.groups[s] + sched.get_choice(s).get_deterministic_choice() for s in range(S)])
    P = ex.matrix[chosen].tocsr()                       # the induced chain, sub-steps included
    actions = [ex.action_of(int(c)) for c in chosen]
    wear = np.array([a == "wear" for a in actions])
    done = ex.labels["done"]
    # one mission step = a decision state's row, then the sub-step of the state it leads to
    E = sp.diags(wear.astype(float)) @ P + sp.diags((~wear).astype(float))
    step = (P @ E).tocsr()
    man = {m.name: m.parameter for m in scenario.manoeuvres}
    classes = list(built.parameters) + [IDLE]
    cls = np.full(S, len(classes) - 1)
    for s in range(S):
        a = actions[s]
        if done[s] or a in ("stop", "wear") or a is None:
            continue
        best = max((n for n in man if a == n or a.startswith(n + "_")), key=len, default=None)
        if best is None:
            raise UsageError(f"action {a!r} is not a manoeuvre of the scenario")
        cls[s] = classes.index(man[best])
    d_of = levels * table[:, z1] + table[:, z2]
    x = np.zeros(S)
    init = built.valuation_of(int(mdp.initial_states[0]))
    for (i1, i2), p in belief.items():
        x[built.state_index({**init, "z1": i1, "z2": i2}, what="the belief's state")] += p
    n = levels * levels
    exact = np.zeros((horizon + 1, n))
    pis = []
    for t in range(horizon + 1):
        exact[t] = np.bincount(d_of, weights=x, minlength=n)
        if t == horizon:
            break
        joint = np.zeros((len(classes), n))
        np.add.at(joint, (cls, d_of), x)
        pd = joint.sum(axis=0)
        pi = np.where(pd > 0, joint / np.where(pd > 0, pd, 1.0), 0.0)
        pi[len(classes) - 1, pd == 0] = 1.0               # unreachable damage: any policy, say idle
        pis.append(pi)
        x = step.T @ x
    qs = {**{k: q[k] for k in built.parameters}, IDLE: 0.0}
    dbn = twin.predict(exact[0], qs, pis, horizon).marginals
    seconds = time.perf_counter() - t0
    pred = twin.Prediction(exact, levels)
    return {
        "schema": SCHEMA, "scenario": scenario.name, "q": q, "horizon": horizon,
        "belief": [[i1, i2, p] for (i1, i2), p in sorted(belief.items())],
        "levels": levels, "policy": "min expected cost scheduler at q (induced chain, position marginalised)",
        "marginals": exact.tolist(), "network_marginals": dbn.tolist(),
        "max_network_difference": float(np.abs(dbn - exact).sum(axis=1).max()),
        "expected_level": pred.expected_level.tolist(), "failure_probability": pred.failure_probability.tolist(),
        "policy_by_step": [pi.tolist() for pi in pis], "classes": classes,
        "model": built.size, "seconds": seconds,
    }


def write_prediction(result: dict, out_dir: Path, times: list[int]) -> list[Path]:
    from . import twin_plots

    out_dir.mkdir(parents=True, exist_ok=True)
    bad = [t for t in times if not 0 <= t <= result["horizon"]]
    if bad:
        raise UsageError(f"--times {bad} lie outside 0..{result['horizon']}")
    doc = {**result, "times": list(times),
           "selected": {str(t): result["marginals"][t] for t in times}}
    path = out_dir / "prediction.json"
    path.write_text(json.dumps(doc, separators=(",", ":")) + "\n", encoding="utf-8")
    fig = twin_plots.plot_prediction(np.array([result["marginals"][t] for t in times]), times,
                                     out_dir / "prediction.svg")
    return [path, Path(fig)]
