"""The online loop's command: ``twinguard monitor`` (one mission, step by step)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from generator import load_scenario
from verifier.core.errors import UsageError
from verifier.core.options import DEFAULT_GAP, DEFAULT_PRECISION, MODES, PLANNERS, RISK_MEASURES, SENSING
from verifier.core.files import prepare_run_folder
from verifier.core.runs import run_folder

from ._common import force_option, given, guarded, max_states_option, pairs, probabilities
from ._format import mission_summary
from ._main import main


def _monitor_options(f):
    """Options shared by monitor and campaign."""
    opts = [
        click.option("--estimator", type=click.Choice(RISK_MEASURES),
                     help="Risk measure of the posteriors (default: the scenario's [verify] estimator)."),
        click.option("--alpha", type=click.FloatRange(0, 1, min_open=True), help="Tail level of VaR/CVaR."),
        click.option("--epsilon", type=click.FloatRange(0, 0.5, min_open=True),
                     help="Worst case = the (1 - epsilon) quantile."),
        click.option("--threshold", type=click.FloatRange(0, 1), help="Safety threshold p, checked at every step."),
        click.option("--mode", type=click.Choice(MODES),
                     help="penalty: fly the min expected cost scheduler; constrained: the cheapest one with "
                          "P[!crash U goal] >= p (randomised; its draws are seeded)."),
        click.option("--steps", type=click.IntRange(1), help="At most this many manoeuvres (default: [monitor] steps)."),
        click.option("--true-q-gen", type=click.FloatRange(0, 1), help="The simulated asset's q_gen."),
        click.option("--true-q-agg", type=click.FloatRange(0, 1), help="The simulated asset's q_agg."),
        click.option("--true-param", "true_params", multiple=True, metavar="NAME=Q",
                     help="The simulated asset's value of any parameter (repeatable)."),
        click.option("--sensing", type=click.Choice(SENSING),
                     help="exact: the damage state is observed; strain: simulated strain sensors, state "
                          "estimation and filtering (the digital twin)."),
        click.option("--precision", type=click.FloatRange(0, 1, min_open=True, max_open=True), default=DEFAULT_PRECISION,
                     show_default=True, help="Relative precision of Storm's sound value iteration."),
        click.option("--planner", type=click.Choice(PLANNERS),
                     help="engine (default): one Storm call per estimate, every flown policy certified on its own "
                          "chain; storm: Storm's full re-verification at every step."),
        click.option("--fast-path/--no-fast-path", "fast_path", default=None,
                     help="The engine flies the previous estimate's policy once it is certified safe at the new "
                          "one, without waiting for Storm (default: on)."),
        click.option("--gap", type=click.FloatRange(0, 1),
                     help=f"The fast path holds while the logged gap to the optimum stays within this "
                          f"(relative; default {DEFAULT_GAP:g}); 0 turns it off."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


SHARED = ("estimator", "alpha", "epsilon", "threshold", "mode", "steps", "sensing", "precision", "planner",
          "fast_path", "gap")


def _build_monitor_options(shared: dict, seed=None, observations=None):
    """MonitorOptions from the shared options, and the names given on the command line."""
    from verifier.monitor import MonitorOptions

    true_q = probabilities(pairs(shared.pop("true_params"), "--true-param"), "--true-param")
    for name in ("q_gen", "q_agg"):
        value = shared.pop(f"true_{name}")
        if value is not None:
            true_q[name] = value
    opts = MonitorOptions(seed=seed, true_q=true_q, observations=observations, **{k: shared[k] for k in SHARED})
    named = {k for k in SHARED if shared[k] is not None and (k != "precision" or given("precision"))}
    named |= {k for k, v in (("seed", seed), ("observations", observations)) if v is not None}
    if true_q:
        named.add("true_q")
    return opts, named


@main.command()
@click.argument("scenario", required=False)
@_monitor_options
@click.option("--seed", type=click.IntRange(0), help="Simulation seed (default: [monitor] seed).")
@click.option("--observations", metavar="FILE.jsonl|-",
              help="Read observed transitions (one JSON object per line) instead of simulating; - is stdin.")
@click.option("--log", "log_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Mission log (JSON lines; default: reports/out/NAME-TIMESTAMP/mission.jsonl).")
@click.option("--resume", is_flag=True, help="Continue the mission in --log from its last complete step.")
@max_states_option
@force_option
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on stdout.")
@click.option("--html/--no-html", default=True, show_default=True,
              help="Also write report.html (and report.md) with the mission figures beside the log.")
@guarded
def monitor(scenario, seed, observations, log_path, resume, max_states, force, as_json, html, **shared):
    """Fly SCENARIO step by step: observe each transition, update the Beta posteriors, re-instantiate
    and re-verify from the current state, and decide the next manoeuvre.

    Exit codes: 0 mission done without alert, 1 crash or an alert (no scheduler met the threshold
    at some step), 2 bad input, 4 certificate or Storm failure.
    """
    from reports import render_run
    from verifier import monitor as mon

    opts, named = _build_monitor_options(shared, seed, observations)
    if resume and log_path is None:
        raise UsageError("--resume needs the log to continue", hint="give --log FILE.jsonl")
    if resume and log_path.exists() and b"\n" in log_path.read_bytes():    # (a torn header: start afresh)
        opts = mon.merge_resume_settings(mon.settings_from_log(log_path), opts, named)
    s = load_scenario(scenario)
    if log_path is None:
        log_path = run_folder(s.name) / "mission.jsonl"
    work = prepare_run_folder(log_path.parent, "monitor", force=force, inputs=(s.path, observations))
    mm = mon.MissionModel(s, work, opts.precision, max_states, force=force)
    settings = opts.resolve(s, mm.parameters)
    bar = click.progressbar(length=settings["steps"], label=f"flying {s.name}", file=sys.stderr, show_pos=True)

    def tell(rec):
        if rec["t"] > 0:
            bar.update(1)
        if rec.get("alert"):
            click.echo(f"\nALERT t={rec['t']}: {rec['alert']['message']}", err=True)
        if rec.get("observation") and rec["observation"].get("deviation"):
            click.echo(f"\nnote t={rec['t']}: the asset flew {rec['observation']['action']}, the plan was "
                       f"{rec['observation']['deviation']['planned']}", err=True)

    mission = mon.Mission(mm, settings, log_path, progress=tell, policy_maps=True)
    with bar:
        summary = mission.run(resume=resume)
    for note in mission.notes:
        click.echo(f"note: {note}", err=True)
    if html:
        render_run(log_path, html=True, md=True)
    if summary.get("kind") == "pending":
        if as_json:
            click.echo(json.dumps({**summary, "log": str(log_path)}, indent=2))
        else:
            click.echo(f"mission paused after {summary['t']} observations (the stream ended); "
                       f"continue with --resume --log {log_path}")
        sys.exit(0)
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    else:
        click.echo(mission_summary(summary, settings, log_path))
        if html:
            click.echo(f"report: {log_path.parent / 'report.html'}")
    sys.exit(1 if summary["outcome"] == "crash" or summary["alerts"] else 0)
