"""The options ``monitor``, ``campaign`` and ``sweep`` share, and the monitor options they make."""

from __future__ import annotations

import click

from twinguard.verifier.core.options import (
    DEFAULT_ALPHA,
    DEFAULT_CREDIBILITY,
    DEFAULT_EPSILON,
    DEFAULT_GAP,
    DEFAULT_PRECISION,
    DEFAULT_THRESHOLD,
    MODES,
    PILOTS,
    PLANNERS,
    RISK_MEASURES,
    ROBUST,
    SENSING,
)

from ._common import PROBABILITY, fixed_values, given


def monitor_options(f):
    """Options shared by monitor and campaign."""
    opts = [
        click.option(
            "--estimator",
            type=click.Choice(RISK_MEASURES + (ROBUST,)),
            help="Risk measure of the posteriors; robust: plan each step over the credible box of the "
            "current posteriors [default: the scenario's [verify] estimator].",
        ),
        click.option(
            "--credibility",
            type=click.FloatRange(0, 1, min_open=True, max_open=True),
            metavar="C",
            help="--estimator robust: the box holds this posterior mass (each parameter's equal-tailed "
            f"interval at level C^(1/n)) [default: the scenario's [verify] credibility, else "
            f"{DEFAULT_CREDIBILITY:g}].",
        ),
        click.option(
            "--alpha",
            type=click.FloatRange(0, 1, min_open=True),
            help=f"Tail level of VaR/CVaR [default: the scenario's [verify] alpha, else {DEFAULT_ALPHA:g}].",
        ),
        click.option(
            "--epsilon",
            type=click.FloatRange(0, 0.5, min_open=True),
            help=f"Worst case = the (1 - epsilon) quantile [default: the scenario's [verify] epsilon, else "
            f"{DEFAULT_EPSILON:g}].",
        ),
        click.option(
            "--threshold",
            type=click.FloatRange(0, 1),
            metavar="P",
            help=f"Safety threshold p, checked at every step [default: the scenario's [verify] threshold, "
            f"else {DEFAULT_THRESHOLD:g}].",
        ),
        click.option(
            "--mode",
            type=click.Choice(MODES),
            help="penalty: fly the min expected cost scheduler; constrained: the cheapest one with "
            "P[!crash U goal] >= p (randomised; its draws are seeded) [default: the scenario's [monitor] "
            "mode, else penalty].",
        ),
        click.option(
            "--steps",
            type=click.IntRange(1),
            help="At most this many manoeuvres [default: the scenario's [monitor] steps, else 200].",
        ),
        click.option("--true-q-gen", type=PROBABILITY, help="The simulated asset's q_gen."),
        click.option("--true-q-agg", type=PROBABILITY, help="The simulated asset's q_agg."),
        click.option(
            "--true-param",
            "true_params",
            multiple=True,
            metavar="NAME=Q",
            help="The simulated asset's value of any parameter (repeatable).",
        ),
        click.option(
            "--sensing",
            type=click.Choice(SENSING),
            help="exact: the damage state is observed; strain: simulated strain sensors, state "
            "estimation and filtering (the digital twin) [default: the scenario's [monitor] sensing, else exact].",
        ),
        click.option(
            "--precision",
            type=click.FloatRange(0, 1, min_open=True, max_open=True),
            default=DEFAULT_PRECISION,
            show_default=True,
            help="Relative precision of Storm's sound value iteration.",
        ),
        click.option(
            "--planner",
            type=click.Choice(PLANNERS),
            help="engine: one Storm call per estimate, every flown policy certified on its own "
            "chain; storm: Storm's full re-verification at every step [default: engine].",
        ),
        click.option(
            "--fast-path/--no-fast-path",
            "fast_path",
            default=None,
            help="The engine flies the previous estimate's policy once it is certified safe at the new "
            "one, without waiting for Storm, and solves the likely next estimate ahead on a helper "
            "process where there is a second core (default: on).",
        ),
        click.option(
            "--gap",
            type=click.FloatRange(0, 1),
            help=f"The fast path holds while the logged gap to the optimum stays within this "
            f"(relative; default {DEFAULT_GAP:g}); 0 turns it off.",
        ),
        click.option(
            "--pilot",
            metavar="FILE.jsonl|-|" + "|".join(PILOTS),
            help="A pilot proposes each manoeuvre (one JSON line per decision, {\"t\": 3, \"action\": ...}; "
            "- is stdin; or a built-in pilot) and the shield flies it only if the mission keeps P[!crash U "
            "goal] >= p, else the planner's action; every step logs the shield's budget and decision.",
        ),
        click.option(
            "--pilot-seed",
            type=click.IntRange(0),
            metavar="S",
            help="--pilot random: the seed of its draws [default: the mission's --seed].",
        ),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


SHARED = (
    "estimator",
    "alpha",
    "epsilon",
    "threshold",
    "mode",
    "steps",
    "sensing",
    "precision",
    "planner",
    "fast_path",
    "gap",
    "credibility",
    "pilot",
    "pilot_seed",
)


def build_monitor_options(shared: dict, seed=None, observations=None):
    """MonitorOptions from the shared options, and the names given on the command line."""
    from twinguard.verifier.monitor import MonitorOptions

    true_q = fixed_values(shared.pop("true_q_gen"), shared.pop("true_q_agg"), shared.pop("true_params"), prefix="true-")
    opts = MonitorOptions(seed=seed, true_q=true_q, observations=observations, **{k: shared[k] for k in SHARED})
    named = {k for k in SHARED if shared[k] is not None and (k != "precision" or given("precision"))}
    named |= {k for k, v in (("seed", seed), ("observations", observations)) if v is not None}
    if true_q:
        named.add("true_q")
    return opts, named
