"""``twinguard evaluate``: a stored scheduler's safety and expected cost at another point, or over a
box of parameters ("what if q had been X?")."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from twinguard.verifier.core.options import DEFAULT_PRECISION

from ._common import fixed_values, guarded, integers, json_option, pairs, q_options
from ._main import main
from ._progress import detail, output_options, say


@main.command(
    short_help="A stored scheduler's (or a mission step's policy's) safety and cost at another q, or over a box of q."
)
@click.argument("target", metavar="RUN_DIR|SCHEDULER.json|MISSION_DIR")
@click.option(
    "--step",
    "step",
    type=click.IntRange(0),
    metavar="T",
    help="MISSION_DIR: evaluate the policy flown at step T [default point: the step's logged estimates, "
    "from its logged state].",
)
@click.option(
    "--at-true",
    "at_true",
    is_flag=True,
    help="With --step: evaluate at the simulated mission's true parameters (the log's header).",
)
@q_options(instead="evaluate there instead of at the run's estimates")
@click.option(
    "--region",
    metavar="LO<=NAME<=HI,...",
    help="Bound the values over a box, e.g. \"0.01<=q_gen<=0.05,0.05<=q_agg<=0.2\" (every parameter, "
    "0 < LO <= HI < 1).",
)
@click.option(
    "--from-state",
    "from_state",
    metavar="VAR=N,...",
    help="Evaluate from this state (variables left out keep their initial value), e.g. x=3,y=1.",
)
@click.option(
    "--model",
    "model",
    type=click.Path(dir_okay=False, path_type=Path),
    metavar="FILE.prism",
    help="The model the scheduler belongs to [default: the NAME.prism next to the scheduler].",
)
@click.option(
    "--const", "consts", multiple=True, metavar="NAME=VALUE", help="Define a constant of the PRISM file (repeatable)."
)
@click.option(
    "--threshold",
    type=click.FloatRange(0, 1),
    metavar="P",
    help="Also decide P[!crash U goal] >= P (exit 0 holds, 1 violated, 3 inconclusive); without it "
    "evaluate reports numbers only.",
)
@click.option(
    "--precision",
    type=click.FloatRange(0, 1, min_open=True, max_open=True),
    default=DEFAULT_PRECISION,
    show_default=True,
    help="Relative precision of the sound value iterations.",
)
@json_option("Print the evaluation as JSON on stdout (schema twinguard.evaluation/1).")
@output_options
@guarded
def evaluate(
    target, step, at_true, q_gen, q_agg, params, region, from_state, model, consts, threshold, precision, as_json
):
    """Evaluate the scheduler of RUN_DIR|SCHEDULER.json (a run folder of verify: the scheduler its verdict is about,
    scheduler_robust.json for a robust run; or a scheduler*.json, deterministic or randomised) on
    its model (the folder's NAME.prism, or --model).

    With --step T, MISSION_DIR is the folder of a `twinguard monitor` run (a scenario or a PRISM
    model with its twin) and the policy flown at step T is evaluated, reconstructed as `explain
    --step` does: from the logged policy map where one is the step's and covers it, else made
    again by Storm (the step's min-cost or max-safety scheduler at its logged estimates and state;
    for a pipelined step the min-cost scheduler of the step before, whose policy it flew). By
    default at the step's logged estimates from its logged state, where the safety and cost are
    checked against the logged plan's (their bounds must overlap; a policy from the logged map that
    disagrees is exit 4) and the output says whether they agree; --param/--q-gen/--q-agg, --at-true
    or --region evaluate it elsewhere, --from-state from another state. A step without a plan, a
    policy only a logged map could give (a robust or constrained step) with no map covering it, a
    step the log does not have and a folder without a mission log are exit 2.

    At a point (--q-gen/--q-agg/--param; default: the estimates the run was verified at): Storm's
    sound bounds on the policy's induced chain of the MDP instantiated there. Over a box (--region):
    sound lower and upper bounds of the value over the whole box (robust value iteration against
    and for the policy; a deterministic scheduler's bounds proven again by Storm's parameter
    lifting), and Storm's values at the box's corners; "value" is the worst corner.

    The scheduler must cover every state it reaches from the start (the model's initial state or
    --from-state), else the file does not match the model and the first uncovered state is named.

    Its stages (the build, each value iteration and corner over a box) go to stderr; -q hides
    them, -v adds what each found.

    Exit codes: 0 done (with --threshold: holds), 1 violated, 3 inconclusive (only with --threshold),
    2 bad input, 4 Storm failure or bounds that contradict each other.
    """
    from twinguard.verifier.api.evaluate import Evaluation, evaluation_document

    start = integers(pairs((from_state,), "--from-state"), "--from-state") if from_state else None
    doc = evaluation_document(
        target,
        step=step,
        at_true=at_true,
        model=model,
        at=fixed_values(q_gen, q_agg, params),
        region=region,
        from_state=start,
        constants=pairs(consts, "--const"),
        threshold=threshold,
        precision=precision,
        progress=say,
        detail=detail,
    )
    if as_json:
        click.echo(json.dumps(doc, indent=2))
    else:
        click.echo(_text(doc))
    sys.exit(Evaluation.of(doc).exit_code)


def _bounds(b: dict, digits: int = 6) -> str:
    return f"{b['value']:.{digits}f} in [{b['lower']:.{digits}f}, {b['upper']:.{digits}f}]"


def _text(doc: dict) -> str:
    s = doc["scheduler"]
    lines = [
        f"scheduler: {s['path']} ({s['kind'] or 'memoryless'}; {s['picked']})",
        f"model: {doc['model']}",
        "from: " + ", ".join(f"{k}={v}" for k, v in doc["from_state"].items()),
    ]
    if "point" in doc:
        lines.append(
            "at: "
            + ", ".join(f"{k}={v:g}" for k, v in doc["point"].items())
            + (f" ({doc['point_source']})" if doc.get("point_source") else "")
        )
        lines.append(f"safety P[!crash U goal] = {_bounds(doc['safety'])}")
        lines.append(f"expected cost = {_bounds(doc['cost'], 4)}")
    else:
        lines.append(
            "over: " + ", ".join(f"{lo:g}<={n}<={hi:g}" for n, (lo, hi) in doc["region"]["parameters"].items())
        )
        sf, c = doc["safety"], doc["cost"]
        lines.append(f"safety over the box in [{sf['lower']:.6f}, {sf['upper']:.6f}] (worst corner {sf['value']:.6f})")
        lines.append(
            f"expected cost over the box in [{c['lower']:.4f}, {c['upper']:.4f}] (worst corner {c['value']:.4f})"
        )
        lines.append(f"bounds: {doc['engine']}")
        for k in doc["corners"]:
            q = ", ".join(f"{n}={v:g}" for n, v in k["q"].items())
            lines.append(f"  corner {q}: safety {k['safety']['value']:.6f}, cost {k['cost']['value']:.4f}")
    if "verdict" in doc:
        lines.append(f"verdict: {doc['verdict']} (threshold {doc['threshold']:g})")
    if "mission_step" in doc:
        lines += _step_lines(doc["mission_step"])
    return "\n".join(lines)


def _step_lines(m: dict) -> list[str]:
    logged = m["logged"]
    lines = [f"mission step t={m['t']} of {m['log']}: policy {logged['policy']}, route {logged['route']}"]
    if isinstance(logged.get("safety"), dict) and isinstance(logged.get("cost"), dict):
        lines.append(f"  logged safety = {_bounds(logged['safety'])}, expected cost = {_bounds(logged['cost'], 4)}")
    agree = m.get("agreement")
    if agree is None:
        lines.append("  (not at the step's estimates and state: no comparison with the logged plan)")
    elif agree["safety"] and agree["cost"]:
        lines.append(f"  agrees with the logged plan: safety and cost ({agree['rule']})")
    else:
        lines.append(f"  DISAGREES with the logged plan: {agree.get('note', agree['rule'])}")
    return lines
