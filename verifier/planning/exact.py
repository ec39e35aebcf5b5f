"""``verify --exact``: the penalty-mode analysis in rational arithmetic. The float analysis runs as
always (its schedulers are the ones exported); then the MDP built exactly at the estimates gives
Pmax and the minimum expected cost from Storm's exact engine, and the two schedulers' induced
chains on it their exact safety and cost. The report's values become the exact ones (with the
fraction as ``"exact"``; value, lower and upper its double rounded to nearest, down and up), the
verdict is decided on the exact safety (holds or violated, never inconclusive), and the
certificate adds, for every value, that the exact one lies within the float run's sound bounds and
that each scheduler attains its optimum within the solver's precision."""

from __future__ import annotations

import math
import time
from fractions import Fraction

from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds, exact_verdict
from twinguard.verifier.core.errors import LimitError, ModelError, UsageError
from twinguard.verifier.core.options import DEFAULT_METHOD, MAX_EXACT_STATES, ROBUST

from .certificate import Certificate, agree
from .checker import Analysis, Checker

KEYS = ("max_safety", "min_cost", "scheduler_safety", "scheduler_cost", "safest_scheduler_safety")


def rounded(x: storm.ExactValue) -> Bounds:
    """An exact value as a double (to nearest) between the doubles that enclose it (down, up)."""
    if isinstance(x, float) and math.isinf(x):
        return Bounds.exact(x)
    v = float(x)
    lo = v if Fraction(v) <= x else math.nextafter(v, -math.inf)
    hi = v if Fraction(v) >= x else math.nextafter(v, math.inf)
    return Bounds(v, lo, hi)


def _within(x: storm.ExactValue, b: Bounds) -> bool:
    """Does the exact value lie within the float bounds (compared as rationals)?"""
    if isinstance(x, float) and math.isinf(x):
        return math.isinf(b.upper)
    return (math.isinf(b.lower) and b.lower < 0 or Fraction(b.lower) <= x) and (
        math.isinf(b.upper) or x <= Fraction(b.upper)
    )


def check_exact_options(
    *, exact: bool, mode: str, estimator: str | None, method: str, properties: tuple[str, ...]
) -> None:
    """What ``--exact`` cannot be combined with (before any work), each refused with the reason."""
    if not exact:
        return
    if mode != "penalty":
        raise UsageError(
            "--exact works in penalty mode only: --mode constrained solves a linear program and a "
            "multi-objective query in floating point",
            hint="drop --exact, or use --mode penalty",
        )
    if estimator == ROBUST:
        raise UsageError(
            "--exact cannot be combined with --estimator robust: the robust plan comes from robust value "
            "iteration and parameter lifting in floating point",
            hint="drop --exact, or use a point estimator (cvar, var, map, mean, worst, fixed)",
        )
    if method != DEFAULT_METHOD:
        raise UsageError(
            f"--exact cannot be combined with --method {method}: the exact engine is Storm's own solver",
            hint="drop --method",
        )
    if properties:
        raise UsageError(
            "--exact checks the safety and cost analysis only; --property is checked in floating point",
            hint="drop --property, or run it without --exact",
        )


def check_exact_size(states: int, source: str) -> None:
    """Refuse a model above :data:`MAX_EXACT_STATES` states (exit 2), naming its size."""
    if states > MAX_EXACT_STATES:
        raise LimitError(
            f"--exact: the model has {states:,} states, more than the {MAX_EXACT_STATES:,} states exact "
            "arithmetic is offered for (the rationals' digits grow with the model, and every step with them)",
            file=source,
            hint="verify it without --exact (Storm's sound bounds)",
        )


def make_exact(result: Analysis, checker: Checker, exact_mdp: storm.Model, mdp: storm.Model) -> None:
    """Replace ``result``'s values, verdict and certificate by the exact ones (module docstring), in
    place. ``exact_mdp``: the MDP built exactly (:func:`~twinguard.verifier.storm.build_exact`),
    with the same states as the float ``mdp`` the analysis ran on."""
    t0 = time.perf_counter()
    if not storm.same_states(exact_mdp, mdp):
        raise ModelError(
            "the exact and the float build of the model differ in their states or choices",
            hint="verify it without --exact",
        )
    if exact_mdp.nr_states:
        storm.with_initial_state(exact_mdp, storm.initial_state(mdp, what="the exact analysis"))
    p = checker.properties
    f = checker.spec.formulas()
    exact: dict[str, storm.ExactValue] = {
        "max_safety": storm.exact_value(exact_mdp, p["max_safety"], what=f"checking {f['max_safety']} exactly"),
        "min_cost": storm.exact_value(exact_mdp, p["min_cost"], what=f"checking {f['min_cost']} exactly"),
    }
    for key, sched, prop in (
        ("scheduler", result.scheduler, "min_cost"),
        ("safest_scheduler", result.safest, "max_safety"),
    ):
        choices = storm.scheduler_choices(sched, mdp.nr_states)
        chain = storm.exact_chain(exact_mdp, choices, p[prop], what=f"applying the {key} to the exact model")
        exact[f"{key}_safety"] = storm.exact_value(chain, p["dtmc_safety"], what=f"the {key}'s exact safety")
        if key == "scheduler":
            exact["scheduler_cost"] = storm.exact_value(chain, p["dtmc_cost"], what=f"the {key}'s exact cost")
    floats = {k: getattr(result, k) for k in KEYS}
    for k in KEYS:
        setattr(result, k, rounded(exact[k]))
    result.exact = {k: storm.exact_text(exact[k]) for k in KEYS}
    safety = exact["scheduler_safety"]
    result.verdict = exact_verdict(safety, result.threshold)
    result.certificate = result.certificate.extend(_certificate(exact, floats, result, checker.precision))
    result.timings["exact"] = time.perf_counter() - t0


def _certificate(
    exact: dict[str, storm.ExactValue], floats: dict[str, Bounds], result: Analysis, precision: float
) -> Certificate:
    cert = Certificate()
    for k in KEYS:
        cert.add(
            f"exact {k.replace('_', ' ')} within the float run's sound bounds",
            rounded(exact[k]),
            floats[k],
            _within(exact[k], floats[k]),
            "Storm's exact engine on the exact model vs Storm's sound bounds on the float model",
        )
    rel = 2 * precision
    cert.add(
        "min-cost scheduler attains the minimum cost (exact)",
        result.min_cost,
        result.scheduler_cost,
        agree(result.min_cost, result.scheduler_cost, rel),
        "Storm's exact engine on the scheduler's induced chain vs on the MDP",
    )
    cert.add(
        "max-safety scheduler attains the maximum safety (exact)",
        result.max_safety,
        result.safest_scheduler_safety,
        agree(result.max_safety, result.safest_scheduler_safety, rel),
        "Storm's exact engine on the scheduler's induced chain vs on the MDP",
    )
    return cert


SHOWN_DIGITS = 40  # an exact value longer than this is left to the report in the verdict line


def exact_clause(verdict: str, safety: str, threshold: float, what: str = "min-cost scheduler") -> str:
    """The verdict line's words for a scheduler's exact safety against the threshold."""
    rel = {"holds": ">=", "violated": "<"}[verdict]
    x = Fraction(safety)
    shown = safety if len(safety) <= SHOWN_DIGITS else "see report.json"
    return f"{what} P[!crash U goal] = {float(x):.10g} exactly ({shown}) {rel} threshold {threshold:g}"
