"""``twinguard verify``: check a scenario or a PRISM MDP once and write its safety report."""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import click

from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.options import (
    DEFAULT_ALPHA,
    DEFAULT_CREDIBILITY,
    DEFAULT_EPSILON,
    DEFAULT_METHOD,
    DEFAULT_MODE,
    DEFAULT_PRECISION,
    DEFAULT_THRESHOLD,
    ESTIMATORS,
    MAX_EXACT_STATES,
    METHODS,
    MODES,
    PRISM_SUFFIXES,
    UNSOUND_METHODS,
)
from twinguard.verifier.core.runs import run_folder

from . import _progress
from ._common import (
    betas,
    fixed_values,
    force_option,
    given,
    guarded,
    integers,
    isolated,
    json_option,
    load,
    max_states_option,
    out_option,
    pairs,
    q_options,
    run_folder_scope,
    time_limit_option,
)
from ._format import verify_summary
from ._main import main

if TYPE_CHECKING:
    from twinguard.generator import Scenario


@main.command(short_help="Verify a scenario or a PRISM MDP once: verdict, bounds, certified scheduler, report.")
@click.argument("target", required=False, metavar="[SCENARIO|FILE.prism]")
@click.option(
    "--estimator",
    type=click.Choice(ESTIMATORS),
    help="Risk measure of the Beta priors that instantiates the parameters [default: the scenario's "
    "[verify] estimator (cvar in the bundled scenarios); for a PRISM file: fixed values, or cvar for the "
    "parameters given a --posterior].",
)
@click.option(
    "--alpha",
    type=click.FloatRange(0, 1, min_open=True),
    help=f"Tail level of VaR/CVaR [default: the scenario's [verify] alpha, else {DEFAULT_ALPHA:g} (the paper)].",
)
@click.option(
    "--epsilon",
    type=click.FloatRange(0, 0.5, min_open=True),
    help=f"Worst case = the (1 - epsilon) quantile [default: the scenario's [verify] epsilon, else "
    f"{DEFAULT_EPSILON:g}].",
)
@click.option(
    "--credibility",
    type=click.FloatRange(0, 1, min_open=True, max_open=True),
    metavar="C",
    help="--estimator robust: the credible box holds this posterior mass (each parameter's "
    "equal-tailed interval at level C^(1/n)) [default: the scenario's [verify] credibility, else "
    f"{DEFAULT_CREDIBILITY:g}].",
)
@click.option(
    "--threshold",
    type=click.FloatRange(0, 1),
    metavar="P",
    help="Safety threshold p of P>=p [!crash U goal] [default: the scenario's [verify] threshold; for a "
    f"PRISM file twinguard generated, the one in its NAME.props; else {DEFAULT_THRESHOLD:g}].",
)
@click.option(
    "--mode",
    type=click.Choice(MODES),
    default=DEFAULT_MODE,
    show_default=True,
    help="penalty: the min expected cost scheduler (failure cost included) and its safety; "
    "constrained: the cheapest scheduler with P[!crash U goal] >= threshold.",
)
@q_options
@click.option(
    "--const", "consts", multiple=True, metavar="NAME=VALUE", help="Define a constant of a PRISM file (repeatable)."
)
@click.option(
    "--property",
    "properties",
    multiple=True,
    metavar="PROP|FILE",
    help="Also check a PRISM property, e.g. 'Pmax=? [F \"goal\"]', or every property of a file (repeatable).",
)
@click.option(
    "--goal-label",
    default="goal",
    show_default=True,
    metavar="LABEL",
    help="Label of the goal states (the safety property is P [ !crash U goal ]).",
)
@click.option("--crash-label", default="crash", show_default=True, metavar="LABEL", help="Label of the crash states.")
@click.option(
    "--done-label",
    default="done",
    show_default=True,
    metavar="LABEL",
    help="Label of goal|crash (falls back to their union if the model has none).",
)
@click.option(
    "--reward",
    default="cost",
    show_default=True,
    metavar="NAME",
    help="Reward structure of the cost to minimise (R{\"NAME\"}min=? [F done]).",
)
@click.option(
    "--precision",
    type=click.FloatRange(0, 1, min_open=True, max_open=True),
    default=DEFAULT_PRECISION,
    show_default=True,
    help="Relative precision of Storm's sound value iteration.",
)
@click.option(
    "--method",
    type=click.Choice(METHODS + tuple(UNSOUND_METHODS)),
    default=DEFAULT_METHOD,
    show_default=True,
    help="Storm's sound solution method for the MDP and its chains (penalty mode). Storm's unsound "
    f"ones ({', '.join(UNSOUND_METHODS)}) are refused with the reason.",
)
@click.option(
    "--exact",
    is_flag=True,
    default=False,
    help="Rational arithmetic end to end (penalty mode, models up to "
    f"{MAX_EXACT_STATES:,} states): the model built exactly at the estimates, Storm's exact engine, "
    "the exact values as fractions in the report, the verdict decided on them.",
)
@click.option(
    "--posterior",
    "posteriors",
    multiple=True,
    metavar="NAME=A:B",
    help="Estimate NAME from Be(A, B) instead of its prior (repeatable), e.g. q_gen=3:120.",
)
@click.option(
    "--from-state",
    "from_state",
    metavar="VAR=N,...",
    help="Verify from this state (variables left out keep their initial value), e.g. x=3,y=1,z1=3.",
)
@click.option(
    "--twin",
    type=click.Path(dir_okay=False, path_type=Path),
    metavar="FILE.toml",
    help="A PRISM model's twin file (as monitor takes it): its model, constants, priors (as --posterior), fixed "
    "parameters, labels, reward, start and [verify] settings; the options given here override it.",
)
@out_option("Report folder [default: reports/out/NAME-TIMESTAMP]; created only when the run has something to write.")
@max_states_option
@time_limit_option
@force_option
@json_option("Print the JSON report on stdout.")
@click.option("--html/--no-html", default=True, show_default=True, help="Also write report.html with its figures.")
@click.option(
    "--explain/--no-explain",
    "explain",
    default=True,
    show_default=True,
    help="Also write explanation.json: the scheduler's most probable crash paths, its critical states and, "
    "for a violated verdict, a witness Storm checks on its own (twinguard explain).",
)
@_progress.output_options
@guarded
def verify(
    target,
    estimator,
    alpha,
    epsilon,
    credibility,
    threshold,
    mode,
    q_gen,
    q_agg,
    params,
    consts,
    properties,
    goal_label,
    crash_label,
    done_label,
    reward,
    precision,
    method,
    exact,
    posteriors,
    from_state,
    twin,
    out_dir,
    max_states,
    time_limit,
    force,
    as_json,
    html,
    explain,
):
    """Verify SCENARIO|FILE.prism (a bundled scenario name, the default uav_delivery; a scenario
    .toml; or a PRISM MDP file) and write into OUT: report.json, report.md, report.html with
    figures/, policy_map.json, explanation.json (unless --no-explain), the rendered NAME.prism and
    NAME.props (a scenario), and the schedulers -- penalty mode: scheduler.json; constrained mode:
    scheduler_constrained.json (randomised), scheduler_constrained_deterministic.json,
    scheduler_max_safety.json, scheduler_min_cost.json; --estimator robust: also
    scheduler_robust.json (the robust plan).

    A PRISM file has no priors: give its parameters values (--q-gen/--q-agg, --param NAME=Q) or a
    posterior (--posterior NAME=A:B, estimated with --estimator, CVaR by default).

    Exit codes: 0 holds (or nothing to decide), 1 violated, 3 inconclusive, 2 bad input, 4 certificate
    disagreement or Storm failure.
    """
    from twinguard.verifier.api.verify import run_verification
    from twinguard.verifier.planning import Spec, VerifyOptions, check_scenario_options

    fixed = fixed_values(q_gen, q_agg, params)
    opts = VerifyOptions(
        mode=mode,
        estimator=estimator,
        alpha=alpha,
        epsilon=epsilon,
        threshold=threshold,
        fixed=fixed,
        precision=precision,
        method=method,
        exact=exact,
        properties=tuple(properties),
        constants=pairs(consts, "--const"),
        spec=Spec(goal=goal_label, crash=crash_label, reward=reward, done=done_label or None),
        max_states=max_states,
        credibility=credibility,
        explain=explain,
    )
    opts.posteriors = betas(pairs(posteriors, "--posterior"), "--posterior")
    if from_state:
        opts.state = integers(pairs((from_state,), "--from-state"), "--from-state")
    opts.progress = _progress.say
    opts.spec_given = any(given(n) for n in ("goal_label", "crash_label", "reward"))
    if twin is not None:
        target = _with_twin(twin, target, opts)
    is_prism = target is not None and Path(target).suffix in PRISM_SUFFIXES
    subject: Path | Scenario
    if is_prism:
        name, source, scenario = Path(target).stem, target, None
        subject = Path(target)
        if not Path(target).is_file():
            raise UsageError("no such PRISM file", hint=f"verify {target}")
    else:
        check_scenario_options(opts)
        scenario = load(target)
        name, source = scenario.name, scenario.path
        subject = scenario
        _check_scenario_values(scenario, opts)
    if opts.state or opts.spec_given:
        _preflight(Path(target) if is_prism else None, scenario, opts, max_states=max_states, time_limit=time_limit)

    def runner(fn, *args):
        return isolated(
            fn,
            *args,
            what=f"verifying {target if is_prism else name}",
            file=str(source),
            max_states=max_states,
            time_limit=time_limit,
        )

    with run_folder_scope(out_dir or run_folder(name), "verify", force=force, inputs=(source,)) as out:
        result = run_verification(subject, opts, runner=runner)
        paths = result.write(out, html=html, force=force, progress=opts.say)
    report = result.verification.report_in(out)
    timings = report.get("timings") or {}
    _progress.detail(
        "timings: " + ", ".join(f"{k} {v:.2f} s" for k, v in timings.items() if isinstance(v, (int, float)))
    )
    if as_json:
        click.echo(json.dumps(result.to_json(out), indent=2))
    else:
        text = verify_summary(report, paths)
        first, _, rest = text.partition("\n")
        click.echo(_progress.verdict_style(first, report["verdict"]) + ("\n" + rest if rest else ""))
    sys.exit(result.exit_code)


def _with_twin(path: Path, target: str | None, opts) -> str:
    """``verify --twin FILE.toml``: the twin's settings in ``opts`` wherever the command line left
    them (a --posterior or --param of a parameter replaces its prior, a --const its value); the
    PRISM file to verify (the twin's model, which ``target``, if given, must be)."""
    from twinguard.generator.twin import load_twin
    from twinguard.verifier.core.risk import Beta
    from twinguard.verifier.planning import Spec

    tw = load_twin(path)
    if target is not None and (
        Path(target).suffix not in PRISM_SUFFIXES or Path(target).resolve() != Path(tw.prism).resolve()
    ):
        raise UsageError(
            f"the twin {path} is of {tw.prism}, not of {target}", hint="give the twin's own model, or the twin alone"
        )
    opts.constants = {**tw.constants, **opts.constants}
    opts.fixed = {**{k: v for k, v in tw.fixed.items() if k not in opts.posteriors}, **opts.fixed}
    priors = {k: Beta(p.prior.alpha, p.prior.beta) for k, p in tw.parameters.items() if k not in opts.fixed}
    opts.posteriors = {**priors, **opts.posteriors}
    for name in ("estimator", "alpha", "epsilon", "threshold", "credibility"):
        if getattr(opts, name) is None:
            setattr(opts, name, getattr(tw.verify, name))
    spec = opts.spec
    opts.spec = Spec(
        goal=spec.goal if given("goal_label") else tw.goal,
        crash=spec.crash if given("crash_label") else tw.crash,
        reward=spec.reward if given("reward") else tw.reward,
        done=spec.done if given("done_label") else tw.done,
    )
    opts.spec_given = opts.spec_given or (opts.spec.goal, opts.spec.crash, opts.spec.reward) != (
        Spec().goal,
        Spec().crash,
        Spec().reward,
    )
    if opts.state is None and tw.start:
        opts.state = dict(tw.start)
    return str(tw.prism)


def _check_scenario_values(scenario, opts) -> None:
    """Before any work: the values and posteriors name the scenario's parameters, and every
    parameter gets a value (the same rule the verifier applies, from the same function)."""
    from twinguard.verifier.planning import estimates_for

    estimates_for(
        scenario,
        list(scenario.parameters),
        estimator=opts.estimator,
        alpha=opts.alpha,
        epsilon=opts.epsilon,
        fixed=opts.fixed,
        posteriors=opts.posteriors,
    )


def _preflight(prism: Path | None, scenario, opts, *, max_states: int, time_limit: float) -> None:
    """Before the build (seconds for a large model): the --from-state variables and values and the
    labels and reward named on the command line exist in the program (parsed only)."""
    from twinguard.generator import render_model
    from twinguard.verifier.storm import describe

    with tempfile.TemporaryDirectory(prefix="twinguard-verify-") as tmp:
        path = prism
        if path is None:
            path = Path(tmp) / f"{scenario.name}.prism"
            path.write_text(render_model(scenario), encoding="utf-8")
        d = isolated(
            describe,
            path,
            opts.constants,
            with_size=False,
            max_states=max_states,
            what=f"parsing {prism or scenario.name}",
            file=str(prism or scenario.path),
            time_limit=time_limit,
        )
    variables = {v["name"]: v for m in d["modules"] for v in m["variables"]}
    for var, value in (opts.state or {}).items():
        if var not in variables:
            raise UsageError(
                f"--from-state: {var} is not a variable of the model", hint=f"variables: {', '.join(variables)}"
            )
        rng = variables[var]["range"]
        lo, hi = (_int(x) for x in rng) if rng else (0, 1)
        if lo is not None and hi is not None and not lo <= value <= hi:
            raise UsageError(f"--from-state: {var}={value} is outside the range of {var} [{lo}..{hi}]")
    if opts.spec_given:
        labels = {lab["name"] for lab in d["labels"]}
        for what, label in (("--goal-label", opts.spec.goal), ("--crash-label", opts.spec.crash)):
            if label not in labels:
                raise UsageError(
                    f"{what} {label}: the model has no label \"{label}\"",
                    hint=f"labels: {', '.join(sorted(labels)) or 'none'}",
                )
        if opts.spec.reward not in d["reward_structures"]:
            raise UsageError(
                f"--reward {opts.spec.reward}: the model has no reward structure \"{opts.spec.reward}\"",
                hint=f"reward structures: {', '.join(d['reward_structures']) or 'none'}",
            )


def _int(text) -> int | None:
    try:
        return int(str(text))
    except ValueError:
        return None
