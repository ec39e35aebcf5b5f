"""The online loop's command: ``twinguard monitor`` (one mission, step by step)."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

import click

from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.missionlog import has_steps
from twinguard.verifier.core.options import DEFAULT_SEED, STEP_PATHS
from twinguard.verifier.core.runs import run_folder

from . import _progress
from ._common import (
    force_option,
    guarded,
    json_option,
    max_states_option,
    out_option,
    run_folder_scope,
)
from ._format import mission_summary, number
from ._main import main
from ._monitor_options import build_monitor_options, monitor_options
from ._twin_options import target_options, twin_options
from .serve import live_page, serve_option


@main.command(short_help="Fly a mission step by step: learn the damage, re-verify, decide each manoeuvre.")
@click.argument("scenario", required=False, metavar="[SCENARIO|MODEL.prism]")
@monitor_options
@twin_options
@click.option(
    "--seed",
    type=click.IntRange(0),
    help=f"Simulation seed [default: the scenario's [monitor] seed, else {DEFAULT_SEED}; printed and logged].",
)
@click.option(
    "--observations",
    metavar="FILE.jsonl|-",
    help="Read observed transitions (one JSON object per line) instead of simulating; - is stdin.",
)
@out_option(
    "Run folder: the log (OUT/mission.jsonl), policy maps, figures and report [default: reports/out/NAME-TIMESTAMP]."
)
@click.option(
    "--log",
    "log_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="The mission log itself (JSON lines); its folder is the run folder [default: OUT/mission.jsonl].",
)
@click.option(
    "--resume", is_flag=True, help="Continue the mission in --log (or OUT/mission.jsonl) from its last complete step."
)
@max_states_option
@force_option
@json_option("Print the summary as JSON on stdout (schema twinguard.mission-summary/1).")
@click.option(
    "--html/--no-html",
    default=True,
    show_default=True,
    help="Also write report.html (and report.md) with the mission figures beside the log.",
)
@click.option(
    "--explain-steps",
    is_flag=True,
    help="Write explanation-tN.json beside the log for every planned step once it is logged: the "
    f"{STEP_PATHS} most probable crash paths of its plan, the critical states, a witness (the file "
    f"`twinguard explain OUT --step N -k {STEP_PATHS}` writes); the live page draws the paths.",
)
@serve_option
@_progress.output_options
@guarded
def monitor(
    scenario,
    seed,
    observations,
    out_dir,
    log_path,
    resume,
    max_states,
    force,
    as_json,
    html,
    explain_steps,
    serve_at,
    **shared,
):
    """Fly SCENARIO (default uav_delivery) -- or any parametric PRISM MDP, MODEL.prism with its
    --twin FILE.toml or the options verify takes for a PRISM file (--const, --posterior NAME=A:B as
    the prior, --param, the labels and reward, --from-state) -- step by step: observe each
    transition, update the Beta posteriors (the model's own factors: conjugate where each step's
    probability is c * q^k * (1-q)^m), re-instantiate and re-verify from the current state, and
    decide the next step.

    \b
    Exit codes (one rule with `campaign`):
      0  the goal was reached without any alert
      1  the mission crashed
      5  no crash, but an alert at some step (no scheduler met the threshold)
      6  no crash, no alert, but unfinished (the stream paused, or --steps cut it)
      2  bad input;  4  certificate or Storm failure
    """
    from twinguard.reports import render_run
    from twinguard.verifier.api.mission import Mission, inputs_of, mission_target, parameters_of
    from twinguard.verifier.monitor.options import resumed_options
    from twinguard.verifier.monitor.pilots import check_pilot
    from twinguard.verifier.monitor.stream import check_source

    target = target_options(shared)
    opts, named = build_monitor_options(shared, seed, observations)
    log_path = _log_path(out_dir, log_path, resume)
    if resume:
        opts = resumed_options(log_path, opts, named)
    if _reads_observations(log_path, resume):
        check_source(opts.observations)  # a missing file, a folder: before any work
        check_pilot(opts.pilot)
    s = mission_target(scenario, **target)
    s.check_size(max_states)  # the size estimate, then every option: before the build
    opts.resolve(s, parameters_of(s))
    if log_path is None:
        log_path = run_folder(s.name) / "mission.jsonl"
    with run_folder_scope(
        log_path.parent,
        "monitor",
        force=force,
        inputs=(*inputs_of(s), observations),
        keep=lambda folder: has_steps(log_path),  # a header alone is not worth keeping
    ) as work:
        with live_page(serve_at, log_path):
            _progress.say(f"building {s.name} (once for the whole mission)")
            mission = Mission(s, folder=work, precision=opts.precision, max_states=max_states, force=force)
            for p, rule in mission.model.learning.items():
                if rule != "conjugate":
                    _progress.warn(f"note: {p} is learned by the rule {rule!r} (the log's header says so)")
            settings = mission.resolve(opts)
            if settings.simulated:
                default = opts.seed is None and s.monitor.seed is None
                _progress.say(
                    f"simulating with seed {settings.seed}"
                    + (" (the default; --seed N for another)" if default else "")
                )
            again = _resume_command(scenario, log_path, explain_steps)
            result = _fly(mission, settings, log_path, s.name, resume, again, explain_steps)
        for note in result.notes:
            _progress.warn(f"note: {note}")
        if html:  # (still holding the folder: the report is this run's too)
            render_run(log_path, html=True, md=True)
    if as_json:
        click.echo(json.dumps(result.to_json(), indent=2))
    elif result.paused:
        line = (
            f"mission paused after {result.steps} observations (the stream ended), {result.alerts} alert(s); "
            f"continue with --resume --log {log_path}"
        )
        click.echo(_progress.verdict_style(line, "alert" if result.alerts else "paused"))
    else:
        text = mission_summary(result.summary, settings, log_path)
        first, _, rest = text.partition("\n")
        verdict = result.outcome if result.outcome == "crash" or not result.alerts else "alert"
        click.echo(_progress.verdict_style(first, verdict) + "\n" + rest)
        if html:
            click.echo(f"report: {log_path.parent / 'report.html'}")
    sys.exit(result.exit_code)


def _log_path(out_dir: Path | None, log_path: Path | None, resume: bool) -> Path | None:
    """The log: --log, else OUT/mission.jsonl (None: the default run folder); --resume needs one."""
    if out_dir is not None and log_path is not None and log_path.parent.resolve() != out_dir.resolve():
        raise UsageError(
            f"--log {log_path} is not in --out {out_dir}", hint="give one of them (the log's folder is the run folder)"
        )
    if log_path is None and out_dir is not None:
        log_path = out_dir / "mission.jsonl"
    if resume and log_path is None:
        raise UsageError("--resume needs the log to continue", hint="give --log FILE.jsonl or --out DIR")
    return log_path


def _resume_command(scenario: str | None, log_path: Path, explain_steps: bool = False) -> str:
    """The command line that continues this mission from its log (its settings come from the log)."""
    words = ["twinguard", "monitor"] + ([scenario] if scenario else []) + ["--resume", "--log", str(log_path)]
    words += ["--explain-steps"] if explain_steps else []
    return " ".join(shlex.quote(w) for w in words)


def _fly(mission, settings, log_path: Path, name: str, resume: bool, again: str, explain_steps: bool = False):
    """The mission with its progress: a bar on a terminal (one unit a manoeuvre, ending at the real
    number flown), one line a step off it; alerts and deviations always shown. Ctrl-C says how to
    resume (``again``) once the log holds a step."""
    last: list[int] = []
    try:
        return _fly_with_bar(mission, settings, log_path, name, resume, last, explain_steps)
    except KeyboardInterrupt:
        if not last:  # nothing logged: the run folder goes, there is nothing to resume
            raise
        stdin = " (with the same observations on stdin: the lines already logged are checked and skipped)"
        raise KeyboardInterrupt(
            f"interrupted after step t={last[-1]}, which the log keeps; resume with: {again}"
            + (stdin if settings.observations == "-" else "")
        ) from None


def _fly_with_bar(mission, settings, log_path: Path, name: str, resume: bool, last: list[int], explain_steps: bool):
    from twinguard.verifier.monitor.expected import expected_steps, spec_of

    # a scenario's spec sizes the bar (its shortest mission); a PRISM model's twin has none: the step cap
    spec = spec_of(mission.scenario)
    with _progress.progress(expected_steps(spec, None, settings.steps), f"flying {name}") as bar:

        def tell(rec):
            last.append(rec["t"])
            if rec.get("kind") == "step" and rec.get("status") == "flying":
                bar.resize(expected_steps(spec, rec, settings.steps))
            if rec["t"] > 0:
                if bar.done == 0 and rec["t"] > 1:
                    bar.start_at(rec["t"] - 1)  # a resumed mission
                obs = rec.get("observation") or {}
                plan = rec.get("plan") or {}
                msg = f"t={rec['t']} {obs.get('action', '')} -> {rec['status']}"
                if plan.get("safety"):
                    msg += f", safety {number(plan['safety']['value'], 6)}"
                shield = rec.get("shield") or {}
                if shield.get("blocked"):
                    msg += f", shield blocked {shield['proposed']} and flies {shield['flown']} ({shield['by']})"
                bar.advance(msg)
            if rec.get("alert"):
                bar.note(f"ALERT t={rec['t']}: {rec['alert']['message']}")
            shield = rec.get("shield") or {}
            if shield.get("alert") and shield["alert"] != rec.get("alert"):
                bar.note(f"ALERT t={rec['t']} (shield): {shield['alert']['message']}")
            if obs_dev := (rec.get("observation") or {}).get("deviation"):
                bar.note(
                    f"note t={rec['t']}: the asset flew {rec['observation']['action']}, the plan was "
                    f"{obs_dev['planned']}"
                )

        return mission.fly(settings, log=log_path, resume=resume, progress=tell, explain_steps=explain_steps)


def _reads_observations(log_path: Path | None, resume: bool) -> bool:
    """Will the run read observations (if it has a stream)? Not a resumed mission that is over."""
    if not (resume and log_path is not None and log_path.exists()):
        return True
    from twinguard.verifier.core.errors import TwinguardError
    from twinguard.verifier.core.missionlog import read_log

    try:
        return read_log(log_path, repair=False)[2] is None
    except TwinguardError:  # the resume itself says what is wrong with the log
        return True
