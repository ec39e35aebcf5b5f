"""The plan at one state of a mission: instantiate at the current estimates, re-verify from the
current state with sound bounds and a certificate, and decide the next manoeuvre (with an alert
when the threshold cannot be met)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from verifier import storm
from verifier.core.bounds import Bounds, verdict_of
from verifier.core.errors import CertificateError, UsageError
from verifier.planning import Solver

from .model import MissionModel


@dataclass
class Plan:
    record: dict
    choice: int | None             # global choice index of the decision
    distribution: dict | None      # action -> probability (randomised constrained scheduler)
    mdp: object = None             # the instantiated MDP (initial state = the current state)
    analysis: object = None


def plan_at(mm: MissionModel, s: int, estimates: dict[str, float], settings: dict,
            rng: np.random.Generator) -> Plan:
    """Instantiate, check from s, certify, decide."""
    t = {}
    t0 = time.perf_counter()
    for k, v in estimates.items():
        if not 0.0 < v < 1.0:
            raise UsageError(f"the estimate of {k} is {v}; the monitor needs estimates strictly inside (0, 1)",
                             hint="use priors with alpha, beta > 1 or another estimator")
    mdp = mm.built.instantiate(estimates)
    storm.with_initial_state(mdp, s)
    t["instantiate"] = time.perf_counter() - t0
    threshold = settings["threshold"]
    a = mm.checker.analyse(mdp, threshold, stopping=mm.stopping)
    t.update(a.timings)
    if not a.certificate.ok:
        raise CertificateError(f"the certificate failed at state {mm.valuation(s)}: {', '.join(a.certificate.failed)}")
    rec = {"max_safety": a.max_safety.as_dict(), "min_cost": a.min_cost.as_dict(),
           "min_cost_scheduler_safety": a.scheduler_safety.as_dict(),
           "safest_scheduler_safety": a.safest_scheduler_safety.as_dict(),
           "verdict": a.verdict, "certificate_ok": True, "threshold": threshold}
    t0 = time.perf_counter()
    if settings["mode"] == "constrained":
        decided = _constrained(mm, s, mdp, a, threshold, rng, rec, t)
    else:
        decided = _penalty(mm, s, a, threshold)
    name, choice, distribution, safety, cost, alert = decided
    t["decide"] = time.perf_counter() - t0
    rec.update(policy=name, safety=safety, expected_cost_to_go=cost, alert=alert)
    return Plan(record={"plan": rec, "timings": t}, choice=choice, distribution=distribution, mdp=mdp, analysis=a)


def _penalty(mm: MissionModel, s: int, a, threshold: float):
    """The min-cost scheduler when its safety is certified >= p, otherwise the safest, with an alert."""
    alert = None
    if a.verdict == "holds":
        sched, name = a.scheduler, "min_cost"
        safety, cost = a.scheduler_safety.as_dict(), a.scheduler_cost.as_dict()
    else:
        alert = _alert(a, threshold, "penalty")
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
    res = solver.solve(threshold, pmax=a.max_safety, penalty_scheduler=a.scheduler, safest_scheduler=a.safest)
    t["constrained"] = time.perf_counter() - t0
    if not res.certificate.ok:
        raise CertificateError(f"the constrained certificate failed at state {mm.valuation(s)}: "
                               f"{', '.join(res.certificate.failed)}")
    ok = res.feasible and verdict_of(res.checked["optimal"]["safety"], threshold) == "holds"
    pol, name = (res.optimal, "constrained") if ok else (res.safest, "max_safety")
    checked = res.checked["optimal" if ok else "safest"]
    rec.update(verdict="holds" if ok else ("violated" if a.max_safety.upper < threshold else "inconclusive"),
               constrained_cost=res.optimal.cost if res.optimal else None,
               optimality_confirmed=res.lp.get("optimality_confirmed"))
    # the solver works on the part reachable from s: its own numbering, the same action names
    pm = solver.pm
    lo, hi = pm.groups[pm.init], pm.groups[pm.init + 1]
    probs = pol.probs[lo:hi]
    probs = probs / probs.sum()
    local = int(rng.choice(len(probs), p=probs)) if np.count_nonzero(probs) > 1 else int(np.argmax(probs))
    choice = mm.choices(s)[pm.arrays.action_of(lo + local)]
    distribution = {pm.arrays.action_of(lo + i): float(p) for i, p in enumerate(probs) if p > 0}
    alert = None if ok else _alert(a, threshold, "constrained")
    return name, choice, distribution, checked["safety"], checked["cost"], alert


def _alert(a, threshold: float, mode: str) -> dict:
    if a.max_safety.upper < threshold:
        kind = "no_safe_scheduler"
        msg = (f"no scheduler meets P[!crash U goal] >= {threshold:g} from here: the best achievable safety is "
               f"in [{a.max_safety.lower:.6f}, {a.max_safety.upper:.6f}]; flying the safest scheduler")
    elif a.max_safety.lower < threshold:
        kind = "inconclusive"
        msg = (f"the best achievable safety [{a.max_safety.lower:.6f}, {a.max_safety.upper:.6f}] straddles "
               f"the threshold {threshold:g}; flying the safest scheduler")
    else:
        kind = "min_cost_unsafe"
        msg = (f"the min-cost scheduler's safety [{a.scheduler_safety.lower:.6f}, {a.scheduler_safety.upper:.6f}] "
               f"is below {threshold:g} although a safer scheduler exists; flying the safest scheduler"
               + (" (--mode constrained flies the cheapest safe one)" if mode == "penalty" else ""))
    return {"kind": kind, "message": msg}
