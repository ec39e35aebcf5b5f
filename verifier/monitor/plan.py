"""The plan at one state of a mission: the certified decision of the next manoeuvre at the current
estimates, with an alert when the threshold cannot be met.

Two planners (``settings.planner``):

* ``engine`` (default, penalty mode): twinguard.verifier.planning.engine. Each step certifies the policy it
  flies on that policy's own chain from the current state at the current estimate (sound bounds of
  its safety and cost); the min-cost solution is computed at every estimate -- on a stopping model
  by certified policy iteration warm-started from the previous estimate's policy (Storm's sound
  value iteration for a mission's first solve and wherever the certificate fails; on a model that
  does not stop, Storm's at every estimate). With the fast path (the default) a step flies the
  previous estimate's min-cost policy as soon as that certificate shows it safe (``route:
  pipelined``) -- the decision waits for no solve -- and the solution at the new estimate, computed
  after the decision, gives the flown policy's gap to the optimum (logged) and the next step's
  policy. The fast path is taken only while the last logged gap is within ``gap``; otherwise a step
  waits for its own solution (``route: full``). Where the engine's solves are Storm's, the monitor
  also names, at each decision, the estimate the mission reaches if the manoeuvre does no damage
  (``speculate``), and the engine starts that solve on a helper process; the next step takes it from
  there when the guess was right.
* ``storm``: every step re-verifies from the current state with Storm -- Pmax, the minimum cost,
  both schedulers, their induced chains and the scipy certificate (twinguard.verifier.planning.Checker) -- as
  the monitor did before the engine (``route: storm``); in constrained mode it runs the constrained
  solver (twinguard.verifier.planning.Solver) at every step.

Constrained mode on the engine (:func:`_constrained_on_engine`) plans like penalty mode wherever the
threshold does not bind -- the min-cost policy certified >= p is the constrained optimum, and where
no policy meets p both fly the safest -- and runs the constrained solver only where it binds.

With the robust estimator (``settings.estimator == "robust"``, ``posteriors`` given) each step plans
over the credible box of the current posteriors (``settings.credibility``; it shrinks as they
concentrate) with twinguard.verifier.planning.robust (``route: robust``): penalty mode flies the plan of least
worst-case cost when its certified worst-case safety from the current state is >= p, otherwise the
plan of greatest worst-case safety (certified too) with an alert; safety and constrained modes fly
the latter. Each plan's worst case is evaluated on its chain from the current state and proven by
twinguard's inductive certificate over the box, its corner values by the engine's certified chain
evaluation (RobustPlanner.certify_step); Storm's parameter lifting and corner values only where that
certificate does not pass. The record carries the box (``region``) and the certified worst-case
bounds (``safety``, ``expected_cost_to_go``), the plan's proven bounds (``robust.value_iteration``:
the chain's where ``robust.certificate`` is "inductive", else the value iteration's) and the proven
ones (``robust.lifting``). The plans themselves come from the robust value iteration on the states
ahead of the current state only (the engine's ``ahead``; its levels and split entries built once per
set of states ahead). The planner's setup (affine arrays, graph levels) is built once per mission
model.
"""

from __future__ import annotations

import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds, verdict_of
from twinguard.verifier.core.errors import CertificateError, UsageError
from twinguard.verifier.core.options import ROBUST
from twinguard.verifier.core.tolerances import at_most
from twinguard.verifier.planning import Analysis, Solver, credible_box
from twinguard.verifier.planning.engine import Solution, gap
from twinguard.verifier.planning.robust import RobustPlanner

from .model import MissionModel
from .settings import MissionSettings


@dataclass
class Plan:
    record: dict
    choice: int  # global choice index of the decision
    distribution: dict | None  # action -> probability (randomised constrained scheduler)
    mdp: storm.Model | None = None  # the instantiated MDP (storm planner: initial state = the current state)
    analysis: Analysis | None = None  # the storm planner's analysis at the estimates
    rows: np.ndarray | None = None  # engine: the flown policy's row per state (for its map)
    solution: Solution | None = None  # engine: the min-cost solution at these estimates
    ahead: np.ndarray | None = None  # engine: the states ahead, where ``rows`` were planned
    state: int | None = None  # the state it plans from (its policy map's initial state)


def plan_at(
    mm: MissionModel,
    s: int,
    estimates: dict[str, float],
    settings: MissionSettings,
    rng: np.random.Generator,
    previous: Solution | None = None,
    previous_gap: float | None = None,
    posteriors: dict | None = None,
    speculate: Callable[[int], None] | None = None,
) -> Plan:
    """The certified decision at state s; ``previous``: the engine's solution at the estimates of
    the step before, ``previous_gap`` the gap logged there (the fast path needs both);
    ``posteriors``: the current Beta posteriors (the robust estimator plans over their box);
    ``speculate``: told the engine's choice as soon as it is made -- on a pipelined step before the
    step's own solve -- so that the monitor can start the next estimate's solve on a helper."""
    if settings.estimator == ROBUST:
        if posteriors is None:
            raise UsageError("the robust estimator plans over the posteriors' credible box; none were given")
        return _plan_robust(mm, s, posteriors, settings)
    for k, v in estimates.items():
        if not 0.0 < v < 1.0:
            raise UsageError(
                f"the estimate of {k} is {v}; the monitor needs estimates strictly inside (0, 1)",
                hint="use priors with alpha, beta > 1 or another estimator",
            )
    if settings.planner == "storm":
        return _plan_storm(mm, s, estimates, settings, rng)
    plan = _plan_engine(mm, s, estimates, settings, previous, previous_gap, speculate)
    if settings.mode != "constrained":
        return plan
    return _constrained_on_engine(mm, s, estimates, settings, rng, plan)


def _constrained_on_engine(
    mm: MissionModel,
    s: int,
    estimates: dict[str, float],
    settings: MissionSettings,
    rng: np.random.Generator,
    plan: Plan,
) -> Plan:
    """Constrained mode on the engine. Where the engine's min-cost policy is certified safe (>= p),
    it is the constrained optimum as well -- the cheapest of all policies meets p -- within the
    engine's gap, as in penalty mode (``constrained: "min-cost policy meets p"``). Where no policy
    can meet p (the engine's Pmax bounds lie below p), the safest policy is flown with an alert, as
    the constrained solver does (``"infeasible"``). Only in between, where the threshold binds, does
    the step run the constrained solver from the current state (``route: storm``)."""
    rec = plan.record["plan"]
    if rec["policy"] == "min_cost" and rec["verdict"] == "holds":
        rec["constrained"] = "min-cost policy meets p"
        return plan
    if rec["policy"] == "max_safety" and Bounds.of_dict(rec["max_safety"]).upper < settings.threshold:
        rec["constrained"] = "infeasible"
        return plan
    full = _plan_storm(mm, s, estimates, settings, rng)
    full.record["plan"]["constrained"] = "threshold binds: constrained solver"
    full.record["timings"]["engine"] = plan.record["timings"]["decision"]
    full.record["timings"]["decision"] += plan.record["timings"]["decision"]
    return full


# -- the engine ---------------------------------------------------------------------------------


def _plan_engine(
    mm: MissionModel,
    s: int,
    q: dict[str, float],
    settings: MissionSettings,
    previous: Solution | None,
    previous_gap: float | None,
    speculate: Callable[[int], None] | None = None,
) -> Plan:
    eng, p = mm.engine, settings.threshold
    t: dict[str, float] = {}
    t0 = time.perf_counter()
    flown = route = None
    if (
        settings.fast_path
        and previous is not None
        and previous_gap is not None
        and previous_gap <= settings.gap
        and previous.policy.covers(s)
    ):
        ev = eng.assess(previous.policy, s, q)
        if verdict_of(ev.safety, p) == "holds":
            flown, route = (previous.policy, ev, "min_cost"), "pipelined"
    t["assess"] = time.perf_counter() - t0
    if flown is not None and previous is not None and speculate is not None:  # (flown comes from previous)
        speculate(previous.policy.choice(s))
    t0 = time.perf_counter()
    ahead = eng.ahead(s)
    # pipelined: while the manoeuvre is flown
    sol = eng.solve(q, s, ahead, start=previous)
    own = eng.assess(sol.policy, s, q)
    t["solve"] = time.perf_counter() - t0
    optimum = sol.optimum
    if not at_most(optimum.lower, own.cost.upper):  # both sound: they differ by rounding only
        raise CertificateError(
            f"the certificate failed at state {mm.valuation(s)}: Storm's lower bound of the "
            f"minimum cost {optimum.lower!r} is above the min-cost policy's evaluated cost "
            f"{own.cost.upper!r}"
        )
    best, alert, t_safe = None, None, 0.0
    if flown is None:
        route = "full"
        if verdict_of(own.safety, p) == "holds":
            flown = (sol.policy, own, "min_cost")
        else:
            t1 = time.perf_counter()
            safest, best = eng.safest(q, s, ahead, start=sol)
            sev = eng.assess(safest, s, q)
            t_safe = time.perf_counter() - t1
            alert = _alert(best, own.safety, p, settings.mode)
            flown = (safest, sev, "max_safety")
    policy, ev, name = flown
    if route == "full" and speculate is not None:
        speculate(policy.choice(s))
    if route == "pipelined":
        t["decision"], t["background"] = t["assess"], t["solve"]
    else:
        t["decision"], t["background"] = t["assess"] + t["solve"] + t_safe, 0.0
    if best is None:  # Pmax is at least what the policies evaluated here achieve
        lo = max(ev.safety.lower, own.safety.lower)
        best = Bounds(max(ev.safety.value, own.safety.value), lo, 1.0)
    rec = {
        "max_safety": best.as_dict(),
        "min_cost": optimum.as_dict(),
        "min_cost_scheduler_safety": own.safety.as_dict(),
        "safest_scheduler_safety": None,
        "verdict": verdict_of(ev.safety, p),
        "certificate_ok": True,
        "threshold": p,
        "route": route,
        "gap": gap(ev.cost, optimum),
        "policy": name,
        "safety": ev.safety.as_dict(),
        "expected_cost_to_go": ev.cost.as_dict(),
        "alert": alert,
    }
    if name == "max_safety":
        rec["safest_scheduler_safety"] = ev.safety.as_dict()
    return Plan(
        record={"plan": rec, "timings": t},
        choice=policy.choice(s),
        distribution=None,
        rows=policy.rows,
        solution=sol,
        ahead=ahead,
        state=s,
    )


# -- robust plans over the credible box ----------------------------------------------------------

_PLANNERS: weakref.WeakKeyDictionary[MissionModel, RobustPlanner] = weakref.WeakKeyDictionary()


def robust_planner(mm: MissionModel) -> RobustPlanner:
    """The mission model's robust planner, built at its first use and kept with the model."""
    planner = _PLANNERS.get(mm)
    if planner is None:
        planner = _PLANNERS[mm] = RobustPlanner(mm.built, mm.checker, stopping=mm.stopping, precision=mm.precision)
    return planner


def _plan_robust(mm: MissionModel, s: int, posteriors: dict, settings: MissionSettings) -> Plan:
    t: dict[str, float] = {}
    t0 = time.perf_counter()
    p, mode = settings.threshold, settings.mode
    if settings.credibility is None:  # MissionSettings gives a robust mission its credibility
        raise UsageError("a robust step needs the credible box's mass (--credibility)")
    box = credible_box({k: posteriors[k] for k in mm.parameters}, settings.credibility, mm.built.ranges)
    planner = robust_planner(mm)
    # the value iteration sweeps the states ahead only where the model stops (the engine's)
    ahead = mm.engine.ahead(s) if planner.on_ahead else None
    t["setup"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    cheap = (
        planner.plan(box, mode="penalty", state=s, on_chain=planner.on_chain, ahead=ahead)
        if mode == "penalty"
        else None
    )
    t["robust_plan"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    cert = planner.certify_step(cheap) if cheap is not None else None
    t["certify"] = time.perf_counter() - t0
    chosen, name, alert = cheap, "min_cost", None
    if cert is None or verdict_of(cert["worst_case_safety"], p) != "holds":
        t0 = time.perf_counter()
        safest = planner.plan(box, mode="safety", state=s, on_chain=planner.on_chain, ahead=ahead)
        safe_cert = planner.certify_step(safest)
        t["robust_safest"] = time.perf_counter() - t0
        best = _max_safety(safest, safe_cert)
        if cert is not None:
            alert = _alert(best, Bounds.of_dict(cert["worst_case_safety"]), p, mode)
        elif verdict_of(safe_cert["worst_case_safety"], p) != "holds":
            alert = _alert(Bounds.of_dict(safe_cert["worst_case_safety"]), best, p, mode)
        if alert is not None:
            alert["message"] += " (worst case over the credible box)"
        chosen, cert, name = safest, safe_cert, "max_safety"
    assert chosen is not None  # the certified cheap plan, or the safest one
    safety, cost = cert["worst_case_safety"], cert["worst_case_cost"]
    t["decision"] = sum(t.values())
    rec = {
        "max_safety": _max_safety(chosen, cert).as_dict(),
        "min_cost": (cheap or chosen).cost.as_dict(),
        "min_cost_scheduler_safety": (cheap or chosen).safety.as_dict(),
        "safest_scheduler_safety": safety if name == "max_safety" else None,
        "verdict": verdict_of(safety, p),
        "certificate_ok": bool(cert["ok"]),
        "threshold": p,
        "route": "robust",
        "gap": None,
        "policy": name,
        "safety": safety,
        "expected_cost_to_go": cost,
        "alert": alert,
        "region": box.as_dict(),
        "robust": {
            "objective": chosen.objective,
            "value_iteration": cert["value_iteration"],
            "lifting": cert["lifting"],
            "proven": cert["proven"],
            "certificate": cert["certificate"],
            "chain_states": cert["chain_states"],
        },
    }
    return Plan(
        record={"plan": rec, "timings": t}, choice=int(chosen.rows[s]), distribution=None, rows=chosen.rows, state=s
    )


def _max_safety(plan, cert: dict) -> Bounds:
    """The robust optimum of worst-case safety: at least the certified plan's proven lower bound."""
    m = plan.max_safety
    lower = max(m.lower, cert["worst_case_safety"]["lower"])
    return Bounds(max(m.value, lower), lower, max(m.upper, lower))


# -- Storm at every step --------------------------------------------------------------------------


def _plan_storm(
    mm: MissionModel, s: int, estimates: dict[str, float], settings: MissionSettings, rng: np.random.Generator
) -> Plan:
    """Instantiate, check from s with Storm, certify, decide."""
    t = {}
    t0 = time.perf_counter()
    mdp = mm.built.instantiate(estimates)
    storm.with_initial_state(mdp, s)
    t["instantiate"] = time.perf_counter() - t0
    threshold = settings.threshold
    a = mm.checker.analyse(mdp, threshold, stopping=mm.stopping)
    t.update(a.timings)
    if not a.certificate.ok:
        raise CertificateError(f"the certificate failed at state {mm.valuation(s)}: {', '.join(a.certificate.failed)}")
    rec = {
        "max_safety": a.max_safety.as_dict(),
        "min_cost": a.min_cost.as_dict(),
        "min_cost_scheduler_safety": a.scheduler_safety.as_dict(),
        "safest_scheduler_safety": a.safest_scheduler_safety.as_dict(),
        "verdict": a.verdict,
        "certificate_ok": True,
        "threshold": threshold,
        "route": "storm",
    }
    t0 = time.perf_counter()
    if settings.mode == "constrained":
        decided = _constrained(mm, s, mdp, a, threshold, rng, rec, t)
    else:
        decided = _penalty(mm, s, a, threshold)
    name, choice, distribution, safety, cost, alert = decided
    t["decide"] = time.perf_counter() - t0
    t["decision"] = sum(v for k, v in t.items() if k != "constrained")  # "constrained" is part of "decide"
    rec.update(
        gap=gap(Bounds.of_dict(cost), a.min_cost), policy=name, safety=safety, expected_cost_to_go=cost, alert=alert
    )
    return Plan(
        record={"plan": rec, "timings": t}, choice=choice, distribution=distribution, mdp=mdp, analysis=a, state=s
    )


def _penalty(mm: MissionModel, s: int, a, threshold: float):
    """The min-cost scheduler when its safety is certified >= p, otherwise the safest, with an alert."""
    alert = None
    if a.verdict == "holds":
        sched, name = a.scheduler, "min_cost"
        safety, cost = a.scheduler_safety.as_dict(), a.scheduler_cost.as_dict()
    else:
        alert = _alert(a.max_safety, a.scheduler_safety, threshold, "penalty")
        sched, name = a.safest, "max_safety"
        safety = a.safest_scheduler_safety.as_dict()
        cost = mm.checker.value(a.safest_induced, "dtmc_cost").as_dict()
    choice = int(mm.groups[s]) + storm.scheduler_choice(sched, s)
    return name, choice, None, safety, cost, alert


def _constrained(mm: MissionModel, s: int, mdp, a, threshold: float, rng, rec: dict, t: dict):
    """The cheapest scheduler with certified safety >= p (randomised: the draw is seeded), or the
    safest one with an alert when there is none."""
    t0 = time.perf_counter()
    solver = Solver(mdp, mm.built.program, mm.spec, mm.precision)
    res = solver.solve(
        threshold, pmax=a.max_safety, penalty_scheduler=a.scheduler, safest_scheduler=a.safest, front=False
    )
    t["constrained"] = time.perf_counter() - t0
    if not res.certificate.ok:
        raise CertificateError(
            f"the constrained certificate failed at state {mm.valuation(s)}: {', '.join(res.certificate.failed)}"
        )
    ok = res.feasible and verdict_of(res.checked["optimal"]["safety"], threshold) == "holds"
    pol, name = (res.optimal, "constrained") if ok else (res.safest, "max_safety")
    assert pol is not None  # ok: feasible, with its optimum
    checked = res.checked["optimal" if ok else "safest"]
    rec.update(
        verdict="holds" if ok else ("violated" if a.max_safety.upper < threshold else "inconclusive"),
        constrained_cost=res.optimal.cost if res.optimal else None,
        optimality_confirmed=res.lp.get("optimality_confirmed"),
    )
    # the solver works on the part reachable from s: its own numbering, the same action names
    pm = solver.pm
    lo, hi = pm.groups[pm.init], pm.groups[pm.init + 1]
    probs = pol.probs[lo:hi]
    probs = probs / probs.sum()
    local = int(rng.choice(len(probs), p=probs)) if np.count_nonzero(probs) > 1 else int(np.argmax(probs))
    action = pm.arrays.action_of(lo + local)
    assert action is not None  # twinguard's templates label every command
    choice = mm.choices(s)[action]
    distribution = {pm.arrays.action_of(lo + i): float(p) for i, p in enumerate(probs) if p > 0}
    alert = None if ok else _alert(a.max_safety, a.scheduler_safety, threshold, "constrained")
    return name, choice, distribution, checked["safety"], checked["cost"], alert


def _alert(max_safety: Bounds, min_cost_safety: Bounds, threshold: float, mode: str) -> dict:
    if max_safety.upper < threshold:
        kind = "no_safe_scheduler"
        msg = (
            f"no scheduler meets P[!crash U goal] >= {threshold:g} from here: the best achievable safety is "
            f"in [{max_safety.lower:.6f}, {max_safety.upper:.6f}]; flying the safest scheduler"
        )
    elif max_safety.lower < threshold:
        kind = "inconclusive"
        msg = (
            f"the best achievable safety [{max_safety.lower:.6f}, {max_safety.upper:.6f}] straddles "
            f"the threshold {threshold:g}; flying the safest scheduler"
        )
    else:
        kind = "min_cost_unsafe"
        msg = (
            f"the min-cost scheduler's safety [{min_cost_safety.lower:.6f}, {min_cost_safety.upper:.6f}] "
            f"is below {threshold:g} although a safer scheduler exists; flying the safest scheduler"
            + (" (--mode constrained flies the cheapest safe one)" if mode == "penalty" else "")
        )
    return {"kind": kind, "message": msg}
