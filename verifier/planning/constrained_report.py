"""The constrained part of a verify report: solve, make every certified scheduler's document, and
say whether the cheapest scheduler with P[!crash U goal] >= p holds."""

from __future__ import annotations

import time

from twinguard.verifier.core.bounds import Bounds, verdict_of

from . import schedulers
from .constrained import Solver


def constrained_section(
    built,
    mdp,
    spec,
    precision: float,
    result,
    threshold: float,
    documents: dict[str, dict],
    timings: dict,
    policy_map: bool = False,
) -> dict:
    """Minimum expected cost subject to P[!crash U goal] >= threshold, with certified schedulers
    (their documents added to ``documents``, file name -> document); with ``policy_map`` also the
    map (policy_map.json) of the scheduler the verdict is about: the constrained optimum, or the
    safest scheduler when no scheduler meets p."""
    t0 = time.perf_counter()
    solver = Solver(mdp, built.program, spec, precision)
    res = solver.solve(
        threshold, pmax=result.max_safety, penalty_scheduler=result.scheduler, safest_scheduler=result.safest
    )
    timings["constrained"] = time.perf_counter() - t0
    timings.update({f"constrained_{k}": v for k, v in res.timings.items()})

    def describe(name, pol, objective):
        if pol is None:
            return None
        file = f"scheduler_{objective}.json"
        documents[file], info = schedulers.policy_document(
            solver.pm, pol, solver.original, built.program, built.variables, file, objective
        )
        return {
            **pol.point(),
            "storm": res.checked.get(name),
            "deterministic": pol.deterministic,
            "source": pol.source,
            "scheduler": info,
        }

    out = {
        "threshold": threshold,
        "feasible": res.feasible,
        "multi_value": res.multi_value,
        "lp": res.lp,
        "optimal": describe("optimal", res.optimal, "constrained"),
        "deterministic": describe("deterministic", res.deterministic, "constrained_deterministic"),
        "safest": describe("safest", res.safest, "max_safety"),
        "pareto": res.pareto,
        "certificate": res.certificate.as_dict(),
    }
    if res.optimal is not None and res.deterministic is not None:
        out["deterministic"]["gap"] = res.deterministic.cost - res.optimal.cost
        out["deterministic"]["note"] = (
            "the cheapest deterministic Pareto vertex meeting p; a deterministic "
            "scheduler off the Pareto vertices can be cheaper"
        )
    if res.feasible:
        assert res.optimal is not None  # a feasible result has its optimum
        b = Bounds.of_dict(res.checked["optimal"]["safety"])
        verdict = verdict_of(b, threshold)
        clause = (
            f"cheapest scheduler with P[!crash U goal] >= {threshold:.10g}: safety in [{b.lower:.6f}, "
            f"{b.upper:.6f}], expected cost {res.optimal.cost:.6f}"
        )
        if not res.lp["optimality_confirmed"]:
            verdict = "inconclusive" if verdict == "holds" else verdict
            clause += " (its safety is certified, its optimality is not: neither Storm's multi() nor the LP ran)"
        out["_scheduler"] = _sched_ref(out["optimal"]["scheduler"])
    else:
        verdict = "violated" if result.max_safety.upper < threshold else "inconclusive"
        clause = (
            f"no scheduler meets P[!crash U goal] >= {threshold:.10g}: the best achievable safety is in "
            f"[{result.max_safety.lower:.6f}, {result.max_safety.upper:.6f}] (safest scheduler exported)"
        )
        out["_scheduler"] = _sched_ref(out["safest"]["scheduler"])
    chosen, objective = (res.optimal, "constrained") if res.feasible else (res.safest, "max_safety")
    out["_policy_map"] = None
    if policy_map and chosen is not None:
        documents["policy_map.json"], out["_policy_map"] = schedulers.policy_map_document_of(
            solver.pm, chosen, solver.original, built, objective=objective
        )
    out["verdict"] = verdict
    out["clause"] = clause
    return out


def _sched_ref(info: dict) -> dict:
    summary = {k: v for k, v in info.items() if k not in ("path", "objective")}
    return {"path": info["path"], "objective": info["objective"], "summary": summary}
