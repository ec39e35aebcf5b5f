"""The policy a mission flew at one logged step, evaluated: ``twinguard evaluate MISSION_DIR --step T``.

The step's model and policy are reconstructed as ``explain --step`` does (:mod:`.mission_step`):
from the logged policy map where one is the step's and covers it, else made again by Storm. The
policy is then a scheduler table (the valuation of every state it reaches from the logged state
-> its action) and is evaluated by :func:`.evaluate.evaluate_stored`, the machinery of a verify
run's scheduler: Storm's sound bounds on its induced chain at a point, or sound bounds over a box.

By default it is evaluated at the step's logged estimates from its logged state: there its safety
and cost are the logged plan's, and :func:`agreement` checks that they are -- both are sound
bounds of the same numbers, so they must overlap (for a robust step, whose logged numbers are the
worst case over its credible box, the point's safety must be at least the logged lower bound and
its cost at most the logged upper bound). A disagreement of a policy from the logged map is a
certificate failure; a re-planned policy that disagrees is not the one the step flew (Storm chose
another of equally good schedulers), and the document says so.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.errors import CertificateError, UsageError
from twinguard.verifier.core.tolerances import at_least, at_most

from .evaluate import evaluate_stored
from .mission_step import LoggedStep, policy_table, read_step, step_model, step_policy

COMMAND = "evaluate"  # the command the reconstruction's hints name


def true_point(step: LoggedStep) -> dict[str, float]:
    """The true parameters of a simulated mission, as its log's header records them."""
    true_q = (step.header.get("settings") or {}).get("true_q")
    if not isinstance(true_q, dict) or not true_q:
        raise UsageError(
            f"{step.log}: the header records no true parameters (settings.true_q): not a simulated mission",
            hint="give the point with --param NAME=Q",
        )
    return {str(k): float(v) for k, v in true_q.items()}


def _overlap(a: Bounds, b: Bounds) -> bool:
    return at_most(a.lower, b.upper) and at_most(b.lower, a.upper)


def agreement(step: LoggedStep, safety: Bounds, cost: Bounds) -> dict[str, Any]:
    """Do the evaluated safety and cost (at the step's estimates, from its state) agree with the
    logged plan's within their bounds? (The module docstring says how.)"""
    logged_safety = Bounds.of_dict(step.plan["safety"])
    logged_cost = Bounds.of_dict(step.plan["expected_cost_to_go"])
    if step.plan.get("route") == "robust":
        how = "at least the logged worst case over the step's credible box"
        ok_safety = at_least(safety.upper, logged_safety.lower)
        ok_cost = at_most(cost.lower, logged_cost.upper)
    else:
        how = "the bounds overlap the logged plan's"
        ok_safety, ok_cost = _overlap(safety, logged_safety), _overlap(cost, logged_cost)
    return {"safety": ok_safety, "cost": ok_cost, "rule": how}


def evaluate_step(
    run_dir: Path,
    t: int,
    *,
    point: dict[str, float] | None = None,
    at_true: bool = False,
    region: str | None = None,
    from_state: dict | None = None,
    threshold: float | None = None,
    precision: float = 1e-6,
    progress: Callable[[str], None] | None = None,
    detail: Callable[[str], None] | None = None,
) -> dict:
    """The ``twinguard.evaluation/1`` document of the policy flown at step ``t`` of the mission in
    ``run_dir``: at ``point`` (default: the step's estimates; ``at_true``: the simulated mission's
    true parameters), or over ``region``, from ``from_state`` (default: the step's state)."""
    say = progress or (lambda message: None)
    step = read_step(Path(run_dir), t, COMMAND)
    given = [w for w, on in (("a point", bool(point)), ("--at-true", at_true), ("--region", region is not None)) if on]
    if len(given) > 1:
        raise UsageError(f"give one of a point (--q-gen/--q-agg/--param), --at-true and --region, not {given}")
    say(f"building {step.prism.name} at the estimates of step t={t}")
    model = step_model(step, precision)
    say(f"the policy of step t={t}")
    policy = step_policy(step, model, COMMAND)
    stored = policy_table(model, policy.probs, f"{step.log} (step t={t})", step.plan.get("policy"))
    if at_true:
        point, point_source = true_point(step), "the simulated mission's true parameters, from the log's header"
    elif region is None and not point:
        point, point_source = dict(step.estimates), f"the logged estimates of step t={t}"
    else:
        point_source = None
    doc = evaluate_stored(
        step.prism,
        stored,
        point=point,
        region=region,
        from_state=from_state,
        constants=step.constants,
        threshold=threshold,
        precision=precision,
        progress=progress,
        detail=detail,
        spec=model.checker.spec,
    )
    doc["scheduler"]["picked"] = f"the policy flown at step t={t}: {policy.source}"
    if point_source:
        doc["point_source"] = point_source
    logged = {
        "policy": step.plan.get("policy"),
        "route": step.plan.get("route"),
        "verdict": step.plan.get("verdict"),
        "safety": step.plan.get("safety"),
        "cost": step.plan.get("expected_cost_to_go"),
    }
    entry: dict[str, Any] = {
        "log": str(step.log),
        "t": t,
        "state": step.state,
        "estimates": step.estimates,
        "source": policy.source,
        "from_logged_map": policy.logged_map,
        "logged": logged,
    }
    at_logged = (
        region is None
        and not at_true
        and doc.get("point") == {p: step.estimates[p] for p in doc.get("point", {})}
        and set(doc.get("point", {})) == set(step.estimates)
        and doc["from_state"] == model.built.valuation_of(model.start)
    )
    if (
        at_logged
        and isinstance(step.plan.get("safety"), dict)
        and isinstance(step.plan.get("expected_cost_to_go"), dict)
    ):
        agree = agreement(step, Bounds.of_dict(doc["safety"]), Bounds.of_dict(doc["cost"]))
        entry["agreement"] = agree
        if not (agree["safety"] and agree["cost"]):
            what = " and ".join(k for k in ("safety", "cost") if not agree[k])
            if policy.logged_map:
                raise CertificateError(
                    f"step t={t} of {step.log}: the {what} of the policy from its logged map, evaluated at the "
                    f"step's estimates and state, disagrees with the logged plan's ({agree['rule']}: no)"
                )
            agree["note"] = (
                f"the re-planned policy's {what} differs from the logged plan's: it is not the policy the step "
                "flew (Storm chose another of the schedulers that are equally good on the step's objective)"
            )
    doc["mission_step"] = entry
    return doc
