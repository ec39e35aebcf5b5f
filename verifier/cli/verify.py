"""``twinguard verify``: check a scenario or a PRISM MDP once and write its safety report."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from generator import load_scenario
from verifier.core.errors import UsageError
from verifier.core.options import DEFAULT_PRECISION, ESTIMATORS, MODES
from verifier.core.files import prepare_run_folder
from verifier.core.runs import json_safe, run_folder

from ._common import (PRISM_SUFFIXES, betas, force_option, given, guarded, integers, isolated, max_states_option,
                      pairs, probabilities, time_limit_option)
from ._format import verify_summary
from ._main import main


@main.command()
@click.argument("target", required=False)
@click.option("--estimator", type=click.Choice(ESTIMATORS),
              help="Risk measure of the Beta priors that instantiates the parameters (default: the scenario's).")
@click.option("--alpha", type=click.FloatRange(0, 1, min_open=True), help="Tail level of VaR/CVaR (paper: 0.25).")
@click.option("--epsilon", type=click.FloatRange(0, 0.5, min_open=True),
              help="Worst case = the (1 - epsilon) quantile.")
@click.option("--threshold", type=click.FloatRange(0, 1), help="Safety threshold p of P>=p [!crash U goal].")
@click.option("--mode", type=click.Choice(MODES), default="penalty", show_default=True,
              help="penalty: the min expected cost scheduler (failure cost included) and its safety; "
                   "constrained: the cheapest scheduler with P[!crash U goal] >= threshold.")
@click.option("--q-gen", type=click.FloatRange(0, 1), help="Fix q_gen (overrides the estimator).")
@click.option("--q-agg", type=click.FloatRange(0, 1), help="Fix q_agg (overrides the estimator).")
@click.option("--param", "params", multiple=True, metavar="NAME=VALUE", help="Fix any parameter (repeatable).")
@click.option("--const", "consts", multiple=True, metavar="NAME=VALUE",
              help="Define a constant of a PRISM file (repeatable).")
@click.option("--property", "properties", multiple=True, metavar="PROP",
              help="Also check a PRISM property, e.g. 'Pmax=? [F \"goal\"]' (repeatable).")
@click.option("--goal-label", default="goal", show_default=True)
@click.option("--crash-label", default="crash", show_default=True)
@click.option("--done-label", default="done", show_default=True,
              help="Label of goal|crash (falls back to their union if the model has none).")
@click.option("--reward", default="cost", show_default=True, help="Reward structure of the cost.")
@click.option("--precision", type=click.FloatRange(0, 1, min_open=True, max_open=True), default=DEFAULT_PRECISION,
              show_default=True, help="Relative precision of Storm's sound value iteration.")
@click.option("--posterior", "posteriors", multiple=True, metavar="NAME=A:B",
              help="Estimate NAME from Be(A, B) instead of its prior (repeatable), e.g. q_gen=3:120.")
@click.option("--from-state", "from_state", metavar="VAR=N,...",
              help="Verify from this state (variables left out keep their initial value), e.g. x=3,y=1,z1=3.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Report folder (default: reports/out/NAME-TIMESTAMP).")
@max_states_option
@time_limit_option
@force_option
@click.option("--json", "as_json", is_flag=True, help="Print the JSON report on stdout.")
@click.option("--html/--no-html", default=True, show_default=True, help="Also write report.html with its figures.")
@guarded
def verify(target, estimator, alpha, epsilon, threshold, mode, q_gen, q_agg, params, consts, properties,
           goal_label, crash_label, done_label, reward, precision, posteriors, from_state, out_dir, max_states,
           time_limit, force, as_json, html):
    """Verify TARGET (a scenario .toml, a bundled scenario name, or a PRISM MDP file; default
    uav_delivery) and write report.json and report.md.

    Exit codes: 0 holds, 1 violated, 3 inconclusive, 2 bad input, 4 certificate or Storm failure.
    """
    from reports import render_run, write_verify_report
    from verifier.planning import EXIT_CODES, Spec, VerifyOptions, verify_prism, verify_scenario

    fixed = probabilities(pairs(params, "--param"), "--param")
    if q_gen is not None:
        fixed["q_gen"] = q_gen
    if q_agg is not None:
        fixed["q_agg"] = q_agg
    opts = VerifyOptions(mode=mode, estimator=estimator, alpha=alpha, epsilon=epsilon, threshold=threshold, fixed=fixed,
                         precision=precision, properties=tuple(properties), constants=pairs(consts, "--const"),
                         spec=Spec(goal=goal_label, crash=crash_label, reward=reward, done=done_label or None),
                         max_states=max_states, force=force)
    opts.posteriors = betas(pairs(posteriors, "--posterior"), "--posterior")
    if from_state:
        opts.state = integers(pairs((from_state,), "--from-state"), "--from-state")
    if sys.stderr.isatty():
        opts.progress = lambda stage: click.echo(f"[twinguard] {stage} ...", err=True)
    opts.spec_given = any(given(n) for n in ("goal_label", "crash_label", "reward"))
    is_prism = target is not None and Path(target).suffix in PRISM_SUFFIXES
    if is_prism:
        name = Path(target).stem
    else:
        if opts.constants:
            raise UsageError("--const is for PRISM files; a scenario fixes its constants itself")
        scenario = load_scenario(target)
        name = scenario.name
    if out_dir is None:
        out_dir = run_folder(name)
    prepare_run_folder(out_dir, "verify", force=force, inputs=(target if is_prism else scenario.path,))
    if is_prism:
        report = isolated(verify_prism, Path(target), out_dir, opts, what=f"verifying {target}", file=str(target),
                          max_states=max_states, time_limit=time_limit)
    else:
        report = isolated(verify_scenario, scenario, out_dir, opts, what=f"verifying {name}", file=scenario.path,
                          max_states=max_states, time_limit=time_limit)
    paths = write_verify_report(report, out_dir)
    if html:
        opts.say("drawing the figures and writing report.html")
        render_run(out_dir, html=True, md=False)
        paths = (*paths, out_dir / "report.html")
    if as_json:
        click.echo(json.dumps(json_safe(report), indent=2))
    else:
        click.echo(verify_summary(report, paths))
    sys.exit(EXIT_CODES[report["verdict"]])
