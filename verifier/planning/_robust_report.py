"""The ``robust`` section of a verify report (``--estimator robust``): the credible box, the robust
plan with its certificate over the box, the CVaR plan's worst case over the same box, the price of
robustness, and the robust verdict (holds only if the proven worst-case lower bound >= p).

The point results of the report stay those of the CVaR estimates (what ``robust`` puts in
``estimates``); this section adds ``region`` and ``results.worst_case_safety`` /
``results.worst_case_cost`` (the robust plan's sound bounds over the box)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from twinguard.verifier import storm
from twinguard.verifier.core.bounds import safety_clause, verdict_of
from twinguard.verifier.core.errors import CertificateError, UsageError
from twinguard.verifier.core.risk import Beta

from . import schedulers
from ._robust_box import Box, credible_box
from ._robust_vi import deterministic
from .checker import Checker
from .properties import overall_verdict
from .robust import RobustPlanner, certify_rows

MAX_INTERVAL_CROSS_CHECK = 200_000  # states: Storm's interval model is built entry by entry in Python


def box_of(estimates: dict, credibility: float, ranges: dict | None = None) -> Box:
    """The credible box of the estimates' posteriors (a parameter fixed by the user: a point), inside
    each parameter's admissible range (``ranges``)."""
    posteriors, fixed = {}, {}
    for name, e in estimates.items():
        if e["estimator"] == "fixed":
            fixed[name] = e["value"]
        elif e.get("posterior"):
            posteriors[name] = Beta(e["posterior"]["alpha"], e["posterior"]["beta"])
        else:
            raise UsageError(f"--estimator robust needs a posterior (or a prior) for {name}")
    box = credible_box(posteriors, credibility, ranges) if posteriors else Box(parameters={}, mass=1.0)
    for name, v in fixed.items():
        if not 0.0 < v < 1.0:
            raise UsageError(f"{name} = {v!r}: the robust box needs values strictly inside (0, 1)")
    params = {n: (box.parameters[n] if n in box.parameters else (fixed[n], fixed[n])) for n in estimates}
    return Box(parameters=params, mass=box.mass, level=box.level, credibility=credibility)


def _at_point(built, checker: Checker, choices: np.ndarray, q: dict, state: int, stopping: bool):
    """Storm's sound safety and cost of a deterministic scheduler at q, and its induced chain."""
    mdp = storm.with_initial_state(built.instantiate(q), state)
    sched = storm.set_choices(checker.scheduler(mdp, "min_cost"), choices)
    dtmc = storm.induced(mdp, sched, what="applying the scheduler")
    return checker.safety(dtmc, dtmc=True, stopping=stopping), checker.value(dtmc, "dtmc_cost"), dtmc


def robust_section(
    prism: Path, program, opts, estimates: dict, threshold: float, out_dir: Path, report: dict, credibility: float
) -> None:
    """Add the robust section to ``report`` (in place; see the module docstring)."""
    t0 = time.perf_counter()
    opts.say(f"robust: building the parametric model of {Path(prism).name}")
    built = storm.build(prism, opts.constants, opts.properties, program=program)
    checker = Checker(built.program, opts.spec, opts.precision)
    box = box_of(estimates, credibility, built.ranges)
    mid = {n: (lo + hi) / 2 for n, (lo, hi) in box.parameters.items()}
    state = (
        built.state_index(opts.state, what="--from-state")
        if opts.state
        else storm.initial_state(built.model, what="robust planning")
    )
    stopping = checker.stops(storm.with_initial_state(built.instantiate(mid), state))
    planner = RobustPlanner(built, checker, stopping=stopping, precision=opts.precision)
    timings = {"build": built.build_seconds, "prepare": time.perf_counter() - t0 - built.build_seconds}
    opts.say("robust: value iteration over the credible box")
    plan = planner.plan(box, mode="penalty" if opts.mode == "penalty" else "safety", state=state)
    timings.update(plan.timings)
    opts.say("robust: parameter lifting of the plan over the box")
    t1 = time.perf_counter()
    cert = planner.certify(plan)
    timings["certify"] = time.perf_counter() - t1
    cross = None
    if built.model.nr_states <= MAX_INTERVAL_CROSS_CHECK:
        opts.say("robust: Storm's interval MDP")
        cross = planner.storm_cross_check(box, plan)
        timings["interval_mdp"] = cross["seconds"]
        if not cross["ok"]:
            raise CertificateError(
                f"Storm's interval MDP finds a robust safety {cross['storm']!r} above twinguard's "
                f"robust optimum {cross['twinguard']}"
            )
    q_point = {n: e["value"] for n, e in estimates.items()}
    choices = plan.local_choices(planner.groups)
    p_safety, p_cost, dtmc = _at_point(built, checker, choices, q_point, state, stopping)
    path = out_dir / "scheduler_robust.json"
    summary = schedulers.export(dtmc, built.program, built.variables, path, objective=plan.objective)
    # the CVaR plan (the min-cost scheduler at the point estimates) over the same box
    opts.say("robust: the CVaR plan over the box")
    t1 = time.perf_counter()
    mdp = storm.with_initial_state(built.instantiate(q_point), state)
    cvar_choices = storm.scheduler_choices(checker.scheduler(mdp, "min_cost"), mdp.nr_states)
    ra = planner.arrays(box)
    probs = deterministic(planner.am, planner.groups[:-1] + cvar_choices)
    vs, vc = ra.solve("safety", policy=probs).at(state), ra.solve("cost", policy=probs).at(state)
    cvar_cert = certify_rows(
        built,
        checker,
        planner.template(),
        cvar_choices,
        box,
        state,
        vs,
        vc,
        stopping=stopping,
        precision=opts.precision,
    )
    c_safety, c_cost, _ = _at_point(built, checker, cvar_choices, q_point, state, stopping)
    timings["cvar_plan"] = time.perf_counter() - t1
    ws, wc = cert["worst_case_safety"], cert["worst_case_cost"]
    verdict = verdict_of(ws, threshold)
    report["region"] = box.as_dict()
    if report.get("results") is not None:
        report["results"]["worst_case_safety"] = ws
        report["results"]["worst_case_cost"] = wc
    timings["total"] = time.perf_counter() - t0
    report["robust"] = {
        "objective": plan.objective,
        "credibility": credibility,
        "verdict": verdict,
        "state": built.valuation_of(state),
        "parametric_states": built.model.nr_states,
        "plan": {
            "worst_case_safety": ws,
            "worst_case_cost": wc,
            "safety_at_estimates": p_safety.as_dict(),
            "cost_at_estimates": p_cost.as_dict(),
            "robust_max_safety": plan.max_safety.as_dict(),
        },
        "certificate": cert,
        "storm_interval": cross,
        "cvar_plan": {
            "worst_case_safety": cvar_cert["worst_case_safety"],
            "worst_case_cost": cvar_cert["worst_case_cost"],
            "safety_at_estimates": c_safety.as_dict(),
            "cost_at_estimates": c_cost.as_dict(),
            "proven": cvar_cert["proven"],
        },
        "price_of_robustness": {
            "at_estimates": p_cost.value - c_cost.value,
            "worst_case": wc["value"] - cvar_cert["worst_case_cost"]["value"],
        },
        "scheduler": {"path": str(path), "objective": plan.objective, "summary": summary},
        "timings": timings,
    }
    report["safety_verdict"] = verdict
    cert_ok = (report.get("certificate") or {}).get("ok", True) and cert["ok"]
    report["verdict"] = overall_verdict(verdict, report.get("properties") or [], cert_ok)
    if report["verdict"] != "error":
        clause = safety_clause(verdict, ws, threshold, what="robust plan")
        report["verdict_line"] = (
            f"Verdict: {verdict.upper()} -- robust over the {box.mass:.4g} credible box: the {clause}"
        )
