"""The mission's summary record: the expected cost at t = 0 against what the mission paid, the cost
split into failure and manoeuvre parts, and the final posteriors against the truth."""

from __future__ import annotations

import math

from twinguard.verifier.core import risk
from twinguard.verifier.core.runs import now

from .settings import MissionSettings


def _cost_value(rec: dict) -> float | None:
    plan = rec.get("plan")
    if not plan:
        return None
    return float(plan["expected_cost_to_go"]["value"])


def reduction(expected: float | None, actual: float) -> float | None:
    if expected and math.isfinite(expected) and expected > 0:
        return 100.0 * (expected - actual) / expected
    return None


def _split(failure_cost: float, first: dict, initial_cost: float, actual: float, crashed: bool) -> dict:
    """The expected cost prices a crash at the failure cost; every mission ends in goal or crash, so
    its failure part is failure_cost * (1 - safety) of the flown policy, the rest is manoeuvres."""
    failure_part = failure_cost * (1.0 - float(first["plan"]["safety"]["value"]))
    actual_manoeuvres = actual - (failure_cost if crashed else 0.0)
    return {
        "expected_failure_cost": failure_part,
        "expected_manoeuvre_cost": initial_cost - failure_part,
        "actual_manoeuvre_cost": actual_manoeuvres,
        "manoeuvre_cost_reduction_percent": reduction(initial_cost - failure_part, actual_manoeuvres),
    }


def summary(
    scenario, settings: MissionSettings, first: dict, final: dict, posteriors: dict[str, risk.Beta], alerts: int
) -> dict:
    initial_cost = _cost_value(first)
    actual = float(final["cumulative_cost"])
    finished = final["status"] in ("goal", "crash")
    # a mission cut short by the step limit has not paid its whole cost: no reduction to state
    cut = reduction(initial_cost, actual) if finished else None
    split = None
    failure_cost = scenario.failure_cost  # None: a twin whose file does not say what a crash costs
    if (
        finished
        and failure_cost is not None
        and first.get("plan")
        and initial_cost is not None
        and math.isfinite(initial_cost)
    ):
        split = _split(float(failure_cost), first, initial_cost, actual, final["status"] == "crash")
    post = {}
    for k, d in posteriors.items():
        entry = {**d.as_dict(), "mean": risk.mean(d), "map": risk.map_estimate(d), "estimate": final["estimates"][k]}
        if settings.true_q:
            entry["true"] = settings.true_q[k]
            entry["error"] = risk.mean(d) - settings.true_q[k]
        post[k] = entry
    return {
        "kind": "summary",
        "time": now(),
        "steps": final["t"],
        "outcome": final["status"],
        "initial_expected_cost": initial_cost,
        "actual_cost": actual,
        "cost_reduction_percent": cut,
        "initial_cost_split": split,
        "alerts": alerts,
        "final_state": final["state"],
        "posteriors": post,
    }
