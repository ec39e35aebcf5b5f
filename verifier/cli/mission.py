"""The online loop's command: ``twinguard monitor`` (one mission, step by step)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from verifier.core import schemas
from verifier.core.errors import UsageError
from verifier.core.options import (DEFAULT_ALPHA, DEFAULT_CREDIBILITY, DEFAULT_EPSILON, DEFAULT_GAP, DEFAULT_PRECISION,
                                   DEFAULT_SEED, DEFAULT_THRESHOLD, MODES, PLANNERS, RISK_MEASURES, ROBUST, SENSING)
from verifier.core.outcomes import mission_exit_code
from verifier.core.runs import run_folder

from . import _progress
from ._common import (fixed_values, force_option, given, guarded, json_option, load, max_states_option, out_option,
                      run_folder_scope)
from ._format import mission_summary, number
from ._main import main


def _monitor_options(f):
    """Options shared by monitor and campaign."""
    opts = [
        click.option("--estimator", type=click.Choice(RISK_MEASURES + (ROBUST,)),
                     help="Risk measure of the posteriors; robust: plan each step over the credible box of the "
                          "current posteriors [default: the scenario's [verify] estimator]."),
        click.option("--credibility", type=click.FloatRange(0, 1, min_open=True, max_open=True), metavar="C",
                     help="--estimator robust: the box holds this posterior mass (each parameter's equal-tailed "
                          f"interval at level C^(1/n)) [default: the scenario's [verify] credibility, else "
                          f"{DEFAULT_CREDIBILITY:g}]."),
        click.option("--alpha", type=click.FloatRange(0, 1, min_open=True),
                     help=f"Tail level of VaR/CVaR [default: the scenario's [verify] alpha, else {DEFAULT_ALPHA:g}]."),
        click.option("--epsilon", type=click.FloatRange(0, 0.5, min_open=True),
                     help=f"Worst case = the (1 - epsilon) quantile [default: the scenario's [verify] epsilon, else "
                          f"{DEFAULT_EPSILON:g}]."),
        click.option("--threshold", type=click.FloatRange(0, 1), metavar="P",
                     help=f"Safety threshold p, checked at every step [default: the scenario's [verify] threshold, "
                          f"else {DEFAULT_THRESHOLD:g}]."),
        click.option("--mode", type=click.Choice(MODES),
                     help="penalty: fly the min expected cost scheduler; constrained: the cheapest one with "
                          "P[!crash U goal] >= p (randomised; its draws are seeded) [default: the scenario's [monitor] "
                          "mode, else penalty]."),
        click.option("--steps", type=click.IntRange(1),
                     help="At most this many manoeuvres [default: the scenario's [monitor] steps, else 200]."),
        click.option("--true-q-gen", type=click.FloatRange(0, 1), help="The simulated asset's q_gen."),
        click.option("--true-q-agg", type=click.FloatRange(0, 1), help="The simulated asset's q_agg."),
        click.option("--true-param", "true_params", multiple=True, metavar="NAME=Q",
                     help="The simulated asset's value of any parameter (repeatable)."),
        click.option("--sensing", type=click.Choice(SENSING),
                     help="exact: the damage state is observed; strain: simulated strain sensors, state "
                          "estimation and filtering (the digital twin) [default: the scenario's [monitor] sensing, else exact]."),
        click.option("--precision", type=click.FloatRange(0, 1, min_open=True, max_open=True), default=DEFAULT_PRECISION,
                     show_default=True, help="Relative precision of Storm's sound value iteration."),
        click.option("--planner", type=click.Choice(PLANNERS),
                     help="engine: one Storm call per estimate, every flown policy certified on its own "
                          "chain; storm: Storm's full re-verification at every step [default: engine]."),
        click.option("--fast-path/--no-fast-path", "fast_path", default=None,
                     help="The engine flies the previous estimate's policy once it is certified safe at the new "
                          "one, without waiting for Storm, and solves the likely next estimate ahead on a helper "
                          "process where there is a second core (default: on)."),
        click.option("--gap", type=click.FloatRange(0, 1),
                     help=f"The fast path holds while the logged gap to the optimum stays within this "
                          f"(relative; default {DEFAULT_GAP:g}); 0 turns it off."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


SHARED = ("estimator", "alpha", "epsilon", "threshold", "mode", "steps", "sensing", "precision", "planner",
          "fast_path", "gap", "credibility")


def _build_monitor_options(shared: dict, seed=None, observations=None):
    """MonitorOptions from the shared options, and the names given on the command line."""
    from verifier.monitor import MonitorOptions

    true_q = fixed_values(shared.pop("true_q_gen"), shared.pop("true_q_agg"), shared.pop("true_params"), prefix="true-")
    opts = MonitorOptions(seed=seed, true_q=true_q, observations=observations, **{k: shared[k] for k in SHARED})
    named = {k for k in SHARED if shared[k] is not None and (k != "precision" or given("precision"))}
    named |= {k for k, v in (("seed", seed), ("observations", observations)) if v is not None}
    if true_q:
        named.add("true_q")
    return opts, named


@main.command(short_help="Fly a mission step by step: learn the damage, re-verify, decide each manoeuvre.")
@click.argument("scenario", required=False)
@_monitor_options
@click.option("--seed", type=click.IntRange(0),
              help=f"Simulation seed [default: the scenario's [monitor] seed, else {DEFAULT_SEED}; printed and logged].")
@click.option("--observations", metavar="FILE.jsonl|-",
              help="Read observed transitions (one JSON object per line) instead of simulating; - is stdin.")
@out_option("Run folder: the log (OUT/mission.jsonl), policy maps, figures and report "
            "[default: reports/out/NAME-TIMESTAMP].")
@click.option("--log", "log_path", type=click.Path(dir_okay=False, path_type=Path),
              help="The mission log itself (JSON lines); its folder is the run folder [default: OUT/mission.jsonl].")
@click.option("--resume", is_flag=True, help="Continue the mission in --log (or OUT/mission.jsonl) from its last "
                                              "complete step.")
@max_states_option
@force_option
@json_option("Print the summary as JSON on stdout (schema twinguard.mission-summary/1).")
@click.option("--html/--no-html", default=True, show_default=True,
              help="Also write report.html (and report.md) with the mission figures beside the log.")
@_progress.output_options
@guarded
def monitor(scenario, seed, observations, out_dir, log_path, resume, max_states, force, as_json, html, **shared):
    """Fly SCENARIO (default uav_delivery) step by step: observe each transition, update the Beta
    posteriors, re-instantiate and re-verify from the current state, and decide the next manoeuvre.

    \b
    Exit codes (one rule with `campaign`):
      0  the goal was reached without any alert
      1  the mission crashed
      5  no crash, but an alert at some step (no scheduler met the threshold)
      6  no crash, no alert, but unfinished (the stream paused, or --steps cut it)
      2  bad input;  4  certificate or Storm failure
    """
    from reports import render_run
    from verifier import monitor as mon

    opts, named = _build_monitor_options(shared, seed, observations)
    log_path = _log_path(out_dir, log_path, resume)
    if resume and log_path.exists() and b"\n" in log_path.read_bytes():    # (a torn header: start afresh)
        opts = mon.merge_resume_settings(mon.settings_from_log(log_path), opts, named)
    s = load(scenario)
    s.check_size(max_states)                # the size estimate, then every option: before the build
    opts.resolve(s, list(s.parameters))
    if log_path is None:
        log_path = run_folder(s.name) / "mission.jsonl"
    with run_folder_scope(log_path.parent, "monitor", force=force, inputs=(s.path, observations),
                          keep=lambda folder: log_path.exists() and log_path.stat().st_size > 0) as work:
        _progress.say(f"building {s.name} (once for the whole mission)")
        mm = mon.MissionModel(s, work, opts.precision, max_states, force=force)
        settings = opts.resolve(s, mm.parameters)
        if settings["source"] == "simulation":
            default = opts.seed is None and s.monitor.seed is None
            _progress.say(f"simulating with seed {settings['seed']}" +
                          (" (the default; --seed N for another)" if default else ""))
        summary, notes = _fly(mon, mm, settings, log_path, s.name, resume)
    for note in notes:
        _progress.warn(f"note: {note}")
    if html:
        render_run(log_path, html=True, md=True)
    alerts = summary.get("alerts")
    if summary.get("kind") == "pending":
        alerts = _alerts_in(log_path)
        if as_json:
            click.echo(json.dumps({"schema": schemas.MISSION_SUMMARY, **summary, "alerts": alerts,
                                   "log": str(log_path)}, indent=2))
        else:
            line = (f"mission paused after {summary['t']} observations (the stream ended), {alerts} alert(s); "
                    f"continue with --resume --log {log_path}")
            click.echo(_progress.verdict_style(line, "alert" if alerts else "paused"))
        sys.exit(mission_exit_code(None, alerts))
    if as_json:
        click.echo(json.dumps({"schema": schemas.MISSION_SUMMARY, **summary}, indent=2))
    else:
        text = mission_summary(summary, settings, log_path)
        first, _, rest = text.partition("\n")
        verdict = summary["outcome"] if summary["outcome"] == "crash" or not alerts else "alert"
        click.echo(_progress.verdict_style(first, verdict) + "\n" + rest)
        if html:
            click.echo(f"report: {log_path.parent / 'report.html'}")
    sys.exit(mission_exit_code(summary["outcome"], alerts))


def _log_path(out_dir: Path | None, log_path: Path | None, resume: bool) -> Path | None:
    """The log: --log, else OUT/mission.jsonl (None: the default run folder); --resume needs one."""
    if out_dir is not None and log_path is not None and log_path.parent.resolve() != out_dir.resolve():
        raise UsageError(f"--log {log_path} is not in --out {out_dir}",
                         hint="give one of them (the log's folder is the run folder)")
    if log_path is None and out_dir is not None:
        log_path = out_dir / "mission.jsonl"
    if resume and log_path is None:
        raise UsageError("--resume needs the log to continue", hint="give --log FILE.jsonl or --out DIR")
    return log_path


def _fly(mon, mm, settings: dict, log_path: Path, name: str, resume: bool):
    """The mission with its progress: a bar on a terminal (one unit a manoeuvre, ending at the real
    number flown), one line a step off it; alerts and deviations always shown."""
    with _progress.progress(settings["steps"], f"flying {name}") as bar:
        def tell(rec):
            if rec["t"] > 0:
                if bar.done == 0 and rec["t"] > 1:
                    bar.start_at(rec["t"] - 1)          # a resumed mission
                obs = rec.get("observation") or {}
                plan = rec.get("plan") or {}
                msg = f"t={rec['t']} {obs.get('action', '')} -> {rec['status']}"
                if plan.get("safety"):
                    msg += f", safety {number(plan['safety']['value'], 6)}"
                bar.advance(msg)
            if rec.get("alert"):
                bar.note(f"ALERT t={rec['t']}: {rec['alert']['message']}")
            if obs_dev := (rec.get("observation") or {}).get("deviation"):
                bar.note(f"note t={rec['t']}: the asset flew {rec['observation']['action']}, the plan was "
                         f"{obs_dev['planned']}")

        mission = mon.Mission(mm, settings, log_path, progress=tell, policy_maps=True)
        summary = mission.run(resume=resume)
    return summary, mission.notes


def _alerts_in(log_path: Path) -> int:
    """The alerted steps of a log so far (a paused mission has no summary to count them)."""
    from verifier.core.missionlog import read_log

    _, steps, _, _ = read_log(log_path, repair=False)
    return sum(1 for r in steps if r.get("alert"))
