"""The ``twinguard`` command line: generate, inspect, verify."""

from __future__ import annotations

import functools
import json
import math
import os
import sys
import traceback
from datetime import datetime
from pathlib import Path

import click

from generator import bundled_scenarios, load_scenario, write_model
from generator.errors import TwinguardError, UsageError
from generator.inspect import format_description

PRISM_SUFFIXES = (".prism", ".nm", ".pm")
DEFAULT_OUT = Path("reports") / "out"


def _fail(message: str, code: int) -> None:
    click.echo(f"error: {message}", err=True)
    sys.exit(code)


def guarded(fn):
    """Turn every twinguard error into ``error: ...`` on stderr and its exit code; no tracebacks."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except TwinguardError as e:
            _fail(str(e), e.exit_code)
        except click.exceptions.Exit:
            raise
        except (KeyboardInterrupt, BrokenPipeError):
            _fail("interrupted", 130)
        except OSError as e:   # an output folder that cannot be written, a file that cannot be read
            where = f"{e.filename}: " if e.filename else ""
            _fail(f"{where}{e.strerror or e}", 2)
        except Exception as e:  # an internal fault: say so, keep the traceback out of the way
            if os.environ.get("TWINGUARD_DEBUG"):
                traceback.print_exc()
            _fail(f"internal error ({type(e).__name__}: {e}); rerun with TWINGUARD_DEBUG=1 for details", 4)

    return wrapper


def _pairs(values: tuple[str, ...], option: str) -> dict[str, str]:
    out = {}
    for v in values:
        for part in v.split(","):
            if not part.strip():
                continue
            if "=" not in part:
                raise UsageError(f"{option} takes NAME=VALUE, got {part!r}")
            k, val = part.split("=", 1)
            out[k.strip()] = val.strip()
    return out


def _probabilities(pairs: dict[str, str], option: str) -> dict[str, float]:
    out = {}
    for k, v in pairs.items():
        try:
            out[k] = float(v)
        except ValueError:
            raise UsageError(f"{option} {k}={v}: {v!r} is not a number") from None
        if not 0.0 <= out[k] <= 1.0:
            raise UsageError(f"{option} {k}={v}: a damage probability must lie in [0, 1]")
    return out


def _betas(pairs: dict[str, str], option: str):
    from verifier.risk import Beta

    out = {}
    for k, v in pairs.items():
        parts = v.split(":")
        try:
            a, b = (float(x) for x in parts)
        except ValueError:
            raise UsageError(f"{option} {k}={v}: write the Beta parameters as A:B, e.g. {k}=2:66") from None
        if not (a > 0 and b > 0 and math.isfinite(a) and math.isfinite(b)):
            raise UsageError(f"{option} {k}={v}: Beta parameters must be finite and > 0")
        out[k] = Beta(a, b)
    return out


def _integers(pairs: dict[str, str], option: str) -> dict[str, int]:
    out = {}
    for k, v in pairs.items():
        try:
            out[k] = int(v)
        except ValueError:
            raise UsageError(f"{option} {k}={v}: {v!r} is not an integer") from None
    return out


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="twinguard")
def main():
    """twinguard: risk-aware, formally verified mission planning for digital twins."""


@main.command()
@click.argument("scenario", required=False)
@click.option("-o", "--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("."),
              show_default=True, help="Folder for NAME.prism and NAME.props.")
@guarded
def generate(scenario, out_dir):
    """Render SCENARIO (a .toml file or a bundled name; default uav_delivery) to PRISM."""
    s = load_scenario(scenario)
    prism, props = write_model(s, out_dir)
    click.echo(f"wrote {prism}\nwrote {props}")


@main.command()
@click.argument("prism_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--const", "consts", multiple=True, metavar="NAME=VALUE", help="Define a constant (repeatable).")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
@click.option("--no-build", is_flag=True, help="Do not build the model (no state counts).")
@guarded
def inspect(prism_file, consts, as_json, no_build):
    """Describe a PRISM file: constants, parameters, variables, labels, rewards, built size."""
    from verifier.model import describe

    d = describe(prism_file, _pairs(consts, "--const"), with_size=not no_build)
    click.echo(json.dumps(d, indent=2) if as_json else format_description(d))


def _summary(report: dict, paths) -> str:
    lines = [report["verdict_line"]]
    m = report["model"]
    lines.append(f"model: {m['source']} ({m['states']} states, {m['transitions']} transitions, "
                 f"{m['choices']} choices)")
    for name, e in report["estimates"].items():
        lines.append(f"  {name} = {e['value']:.6f} ({e['estimator']})")
    res = report["results"]
    if res:
        for key, label in (("max_safety", "max safety"), ("min_cost", "min expected cost"),
                           ("scheduler_safety", "min-cost scheduler safety"),
                           ("scheduler_cost", "min-cost scheduler cost")):
            b = res[key]
            lines.append(f"  {label:27s} {b['value']:.6f}  [{b['lower']:.6f}, {b['upper']:.6f}]")
        c = report.get("constrained")
        if c and c["optimal"]:
            lines.append(f"  constrained optimum         {c['optimal']['cost']:.6f}  (safety {c['optimal']['safety']:.6f}, "
                         f"{c['optimal']['scheduler']['kind']}; Storm multi() {c['multi_value']})")
            d = c["deterministic"]
            lines.append(f"  best deterministic vertex   {d['cost']:.6f}  (safety {d['safety']:.6f}, gap {d['gap']:.6g})")
        cert = report["certificate"]
        lines.append(f"  certificate: {'ok' if cert['ok'] else 'DISAGREEMENT'} ({len(cert['checks'])} checks)")
    for p in report["properties"]:
        v = f" -> {p['verdict']}" if p["verdict"] else ""
        lines.append(f"  {p['property']}: {p['value']:.10g}  [{p['lower']:.10g}, {p['upper']:.10g}]{v}")
    lines.append("report: " + " , ".join(str(p) for p in paths))
    return "\n".join(lines)


@main.command()
@click.argument("target", required=False)
@click.option("--estimator", type=click.Choice(["cvar", "var", "map", "mean", "worst", "fixed"]),
              help="Risk measure of the Beta priors that instantiates the parameters (default: the scenario's).")
@click.option("--alpha", type=click.FloatRange(0, 1, min_open=True), help="Tail level of VaR/CVaR (paper: 0.25).")
@click.option("--epsilon", type=click.FloatRange(0, 1, min_open=True, max_open=True),
              help="Worst case = the (1 - epsilon) quantile.")
@click.option("--threshold", type=click.FloatRange(0, 1), help="Safety threshold p of P>=p [!crash U goal].")
@click.option("--mode", type=click.Choice(["penalty", "constrained"]), default="penalty", show_default=True,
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
@click.option("--precision", type=click.FloatRange(0, 1, min_open=True, max_open=True), default=1e-6,
              show_default=True, help="Relative precision of Storm's sound value iteration.")
@click.option("--posterior", "posteriors", multiple=True, metavar="NAME=A:B",
              help="Estimate NAME from Be(A, B) instead of its prior (repeatable), e.g. q_gen=3:120.")
@click.option("--from-state", "from_state", metavar="VAR=N,...",
              help="Verify from this state (variables left out keep their initial value), e.g. x=3,y=1,z1=3.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Report folder (default: reports/out/NAME-TIMESTAMP).")
@click.option("--json", "as_json", is_flag=True, help="Print the JSON report on stdout.")
@click.option("--html/--no-html", default=True, show_default=True, help="Also write report.html with its figures.")
@guarded
def verify(target, estimator, alpha, epsilon, threshold, mode, q_gen, q_agg, params, consts, properties,
           goal_label, crash_label, done_label, reward, precision, posteriors, from_state, out_dir, as_json, html):
    """Verify TARGET (a scenario .toml, a bundled scenario name, or a PRISM MDP file; default
    uav_delivery) and write report.json and report.md.

    Exit codes: 0 holds, 1 violated, 3 inconclusive, 2 bad input, 4 certificate or Storm failure.
    """
    from verifier import analysis
    from verifier.pipeline import EXIT_CODES, VerifyOptions, verify_prism, verify_scenario
    from verifier.report import write

    fixed = _probabilities(_pairs(params, "--param"), "--param")
    if q_gen is not None:
        fixed["q_gen"] = q_gen
    if q_agg is not None:
        fixed["q_agg"] = q_agg
    opts = VerifyOptions(mode=mode, estimator=estimator, alpha=alpha, epsilon=epsilon, threshold=threshold, fixed=fixed,
                         precision=precision, properties=tuple(properties), constants=_pairs(consts, "--const"),
                         spec=analysis.Spec(goal=goal_label, crash=crash_label, reward=reward,
                                            done=done_label or None))
    opts.posteriors = _betas(_pairs(posteriors, "--posterior"), "--posterior")
    if from_state:
        opts.state = _integers(_pairs((from_state,), "--from-state"), "--from-state")
    if sys.stderr.isatty():
        opts.progress = lambda stage: click.echo(f"[twinguard] {stage} ...", err=True)
    ctx = click.get_current_context()
    opts.spec_given = any(ctx.get_parameter_source(n) != click.core.ParameterSource.DEFAULT
                          for n in ("goal_label", "crash_label", "reward"))
    is_prism = target is not None and Path(target).suffix in PRISM_SUFFIXES
    if is_prism:
        name = Path(target).stem
    else:
        if opts.constants:
            raise UsageError("--const is for PRISM files; a scenario fixes its constants itself")
        scenario = load_scenario(target)
        name = scenario.name
    if out_dir is None:
        out_dir = DEFAULT_OUT / f"{name}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    report = verify_prism(Path(target), out_dir, opts) if is_prism else verify_scenario(scenario, out_dir, opts)
    paths = write(report, out_dir)
    if html:
        from verifier.htmlreport import render_run
        opts.say("drawing the figures and writing report.html")
        render_run(out_dir, html=True, md=False)
        paths = (*paths, out_dir / "report.html")
    if as_json:
        from verifier.report import _json_safe
        click.echo(json.dumps(_json_safe(report), indent=2))
    else:
        click.echo(_summary(report, paths))
    sys.exit(EXIT_CODES[report["verdict"]])


def _monitor_options(f):
    """Options shared by monitor and campaign."""
    opts = [
        click.option("--estimator", type=click.Choice(["cvar", "var", "map", "mean", "worst"]),
                     help="Risk measure of the posteriors (default: the scenario's [verify] estimator)."),
        click.option("--alpha", type=click.FloatRange(0, 1, min_open=True), help="Tail level of VaR/CVaR."),
        click.option("--epsilon", type=click.FloatRange(0, 1, min_open=True, max_open=True),
                     help="Worst case = the (1 - epsilon) quantile."),
        click.option("--threshold", type=click.FloatRange(0, 1), help="Safety threshold p, checked at every step."),
        click.option("--mode", type=click.Choice(["penalty", "constrained"]),
                     help="penalty: fly the min expected cost scheduler; constrained: the cheapest one with "
                          "P[!crash U goal] >= p (randomised; its draws are seeded)."),
        click.option("--steps", type=click.IntRange(1), help="At most this many manoeuvres (default: [monitor] steps)."),
        click.option("--true-q-gen", type=click.FloatRange(0, 1), help="The simulated asset's q_gen."),
        click.option("--true-q-agg", type=click.FloatRange(0, 1), help="The simulated asset's q_agg."),
        click.option("--true-param", "true_params", multiple=True, metavar="NAME=Q",
                     help="The simulated asset's value of any parameter (repeatable)."),
        click.option("--sensing", type=click.Choice(["exact", "strain"]),
                     help="exact: the damage state is observed; strain: simulated strain sensors, state "
                          "estimation and filtering (the digital twin)."),
        click.option("--precision", type=click.FloatRange(0, 1, min_open=True, max_open=True), default=1e-6,
                     show_default=True, help="Relative precision of Storm's sound value iteration."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def _build_monitor_options(estimator, alpha, epsilon, threshold, mode, steps, true_q_gen, true_q_agg,
                           true_params, sensing, precision, seed=None, observations=None):
    from verifier.monitor import MonitorOptions

    true_q = _probabilities(_pairs(true_params, "--true-param"), "--true-param")
    if true_q_gen is not None:
        true_q["q_gen"] = true_q_gen
    if true_q_agg is not None:
        true_q["q_agg"] = true_q_agg
    opts = MonitorOptions(estimator=estimator, alpha=alpha, epsilon=epsilon, threshold=threshold, mode=mode,
                          steps=steps, seed=seed, true_q=true_q, observations=observations, sensing=sensing,
                          precision=precision)
    given = {k for k, v in (("estimator", estimator), ("alpha", alpha), ("epsilon", epsilon),
                            ("threshold", threshold), ("mode", mode), ("steps", steps), ("seed", seed),
                            ("observations", observations), ("sensing", sensing)) if v is not None}
    if true_q:
        given.add("true_q")
    if click.get_current_context().get_parameter_source("precision") != click.core.ParameterSource.DEFAULT:
        given.add("precision")
    return opts, given


def _fmt_beta(p: dict) -> str:
    return f"Be({p['alpha']:g}, {p['beta']:g})"


def _mission_summary(summary: dict, settings: dict, log_path) -> str:
    s = summary
    head = {"goal": "GOAL REACHED", "crash": "CRASH", "steps_exhausted": "NOT FINISHED (step limit)"}.get(
        s["outcome"], s["outcome"].upper())
    src = f"seed {settings['seed']}" if settings["source"] == "simulation" else f"stream {settings['observations']}"
    lines = [f"mission: {head} after {s['steps']} steps ({src}; {settings['estimator']}, {settings['mode']} mode, "
             f"threshold {settings['threshold']:g})"]
    e0, c, r = s["initial_expected_cost"], s["actual_cost"], s["cost_reduction_percent"]
    lines.append(f"  initial expected cost (t = 0, prior)  {e0:.3f}" if e0 is not None else
                 "  initial expected cost: none (the mission started in goal or crash)")
    lines.append(f"  actual total cost                     {c:.3f}")
    if r is not None:
        lines.append(f"  cost reduction                        {r:.2f} %")
    sp = s.get("initial_cost_split")
    if sp:
        lines.append(f"    of which expected failure cost      {sp['expected_failure_cost']:.3f} (failure cost x P(crash))")
        if sp["manoeuvre_cost_reduction_percent"] is not None:
            lines.append(f"    manoeuvre cost: expected {sp['expected_manoeuvre_cost']:.3f}, actual "
                         f"{sp['actual_manoeuvre_cost']:.3f}, reduction {sp['manoeuvre_cost_reduction_percent']:.2f} %")
    lines.append(f"  alerts                                {s['alerts']}")
    for k, p in s["posteriors"].items():
        true = f", true {p['true']:.4f}" if "true" in p else ""
        lines.append(f"  {k}: {_fmt_beta(p)}, mean {p['mean']:.4f}, estimate {p['estimate']:.4f}{true}")
    lines.append(f"log: {log_path}")
    return "\n".join(lines)


@main.command()
@click.argument("scenario", required=False)
@_monitor_options
@click.option("--seed", type=click.IntRange(0), help="Simulation seed (default: [monitor] seed).")
@click.option("--observations", metavar="FILE.jsonl|-",
              help="Read observed transitions (one JSON object per line) instead of simulating; - is stdin.")
@click.option("--log", "log_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Mission log (JSON lines; default: reports/out/NAME-TIMESTAMP/mission.jsonl).")
@click.option("--resume", is_flag=True, help="Continue the mission in --log from its last complete step.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on stdout.")
@click.option("--html/--no-html", default=True, show_default=True,
              help="Also write report.html (and report.md) with the mission figures beside the log.")
@guarded
def monitor(scenario, estimator, alpha, epsilon, threshold, mode, steps, true_q_gen, true_q_agg, true_params,
            sensing, precision, seed, observations, log_path, resume, as_json, html):
    """Fly SCENARIO step by step: observe each transition, update the Beta posteriors, re-instantiate
    and re-verify from the current state, and decide the next manoeuvre.

    Exit codes: 0 mission done without alert, 1 crash or an alert (no scheduler met the threshold
    at some step), 2 bad input, 4 certificate or Storm failure.
    """
    from verifier import monitor as mon

    opts, given = _build_monitor_options(estimator, alpha, epsilon, threshold, mode, steps, true_q_gen,
                                         true_q_agg, true_params, sensing, precision, seed, observations)
    if resume and log_path is None:
        raise UsageError("--resume needs the log to continue", hint="give --log FILE.jsonl")
    if resume and log_path.exists() and b"\n" in log_path.read_bytes():    # (a torn header: start afresh)
        opts = mon.merge_resume_settings(mon.settings_from_log(log_path), opts, given)
    s = load_scenario(scenario)
    if log_path is None:
        log_path = DEFAULT_OUT / f"{s.name}-{datetime.now().strftime('%Y%m%d-%H%M%S')}" / "mission.jsonl"
    work = log_path.parent
    mm = mon.MissionModel(s, work, opts.precision)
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
        from verifier.htmlreport import render_run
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
        click.echo(_mission_summary(summary, settings, log_path))
        if html:
            click.echo(f"report: {log_path.parent / 'report.html'}")
    sys.exit(1 if summary["outcome"] == "crash" or summary["alerts"] else 0)


@main.command()
@click.argument("scenario", required=False)
@_monitor_options
@click.option("--runs", type=click.IntRange(1), default=20, show_default=True, help="Number of missions.")
@click.option("--seed", "seed0", type=click.IntRange(0), default=0, show_default=True,
              help="Seed of the first mission; mission i uses seed + i.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Folder for the mission logs and campaign.json (default: reports/out/campaign-NAME-TIMESTAMP); "
                   "an existing folder resumes the campaign.")
@click.option("--json", "as_json", is_flag=True, help="Print campaign.json on stdout.")
@guarded
def campaign(scenario, estimator, alpha, epsilon, threshold, mode, steps, true_q_gen, true_q_agg, true_params,
             sensing, precision, runs, seed0, out_dir, as_json):
    """Fly RUNS seeded missions of SCENARIO and report the mean and 95 % confidence intervals of the
    cost reduction, the crash rate and the final posterior error."""
    from verifier import monitor as mon

    opts, _ = _build_monitor_options(estimator, alpha, epsilon, threshold, mode, steps, true_q_gen, true_q_agg,
                                     true_params, sensing, precision, seed=seed0)
    s = load_scenario(scenario)
    if out_dir is None:
        out_dir = DEFAULT_OUT / f"campaign-{s.name}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    mm = mon.MissionModel(s, out_dir, opts.precision)
    settings = opts.resolve(s, mm.parameters)
    with click.progressbar(length=runs, label=f"{runs} missions of {s.name}", file=sys.stderr, show_pos=True) as bar:
        result = mon.campaign(mm, settings, runs, seed0, out_dir, progress=lambda i, summ: bar.update(1))
    path = out_dir / "campaign.json"
    from verifier.report import _json_safe
    path.write_text(json.dumps(_json_safe(result), indent=2) + "\n", encoding="utf-8")
    if as_json:
        click.echo(json.dumps(_json_safe(result), indent=2))
    else:
        click.echo(_campaign_table(result, path))


def _campaign_table(c: dict, path) -> str:
    def ci(d, fmt="{:.2f}"):
        if d["mean"] is None:
            return "n/a"
        if d["ci95"] is None:
            return fmt.format(d["mean"])
        return f"{fmt.format(d['mean'])}  [{fmt.format(d['ci95'][0])}, {fmt.format(d['ci95'][1])}]"

    def rate(d):
        return f"{100 * d['rate']:.1f} %  [{100 * d['ci95'][0]:.1f}, {100 * d['ci95'][1]:.1f}]"

    st = c["settings"]
    lines = [f"campaign {c['scenario']}: {c['runs']} missions, seeds {c['seeds'][0]}..{c['seeds'][1]} "
             f"({st['estimator']}, {st['mode']} mode, threshold {st['threshold']:g})",
             "  quantity                          mean  [95 % CI]",
             f"  initial expected cost (prior)     {ci(c['initial_expected_cost'])}",
             f"  actual total cost                 {ci(c['actual_cost'])}",
             f"  cost reduction (%)                {ci(c['cost_reduction_percent'])}",
             f"  expected failure cost at t = 0    {ci(c['expected_failure_cost'])}",
             f"  manoeuvre-cost reduction (%)      {ci(c['manoeuvre_cost_reduction_percent'])}",
             f"  steps flown                       {ci(c['steps'], '{:.1f}')}",
             f"  goal rate                         {rate(c['goal_rate'])}",
             f"  crash rate                        {rate(c['crash_rate'])}",
             f"  missions with an alert            {c['runs_with_alerts']}"]
    for p, e in c["posterior_error"].items():
        lines.append(f"  {p} posterior mean - true        {ci(e['signed'], '{:+.4f}')}  (|error| {ci(e['absolute'], '{:.4f}')})")
    lines.append(f"campaign: {path}")
    return "\n".join(lines)


@main.command()
@click.argument("scenario", required=False)
@click.option("--sigma", type=click.FloatRange(0, min_open=True), help="Override the sensor noise (microstrain).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Also write sensors.json and confusion.svg into this folder.")
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON.")
@guarded
def sensors(scenario, sigma, out_dir, as_json):
    """Build (or load from the cache) the strain-sensor confusion matrix of SCENARIO's [sensors] and
    report the state estimator's accuracy (the paper: 75.4 %, z1 100 %, every error in z2).

    The cache lives in $TWINGUARD_CACHE (default ~/.cache/twinguard), keyed by the sensor parameters."""
    import dataclasses
    from verifier.sensing import cache_dir, sensor_model_for
    from verifier.sensors import confusion_matrix

    s = load_scenario(scenario)
    model = sensor_model_for(s)
    if sigma is not None:
        model = dataclasses.replace(model, sigma=sigma)
    total = model.n_states * model.n_realisations
    with click.progressbar(length=total, label="confusion matrix", file=sys.stderr) as bar:
        seen = [0]

        def tick(done, _total):
            bar.update(done - seen[0])
            seen[0] = done
        conf = confusion_matrix(model, cache_dir(), progress=tick)
    d = {"scenario": s.name, "sensor_key": model.key(), "source": conf.source, "sigma": model.sigma,
         "realisations": model.n_realisations, **conf.as_dict()}
    if out_dir is not None:
        from verifier.twin_plots import plot_confusion
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "sensors.json").write_text(json.dumps(d, indent=2) + "\n", encoding="utf-8")
        plot_confusion(conf, out_dir / "confusion.svg")
    if as_json:
        click.echo(json.dumps(d, indent=2))
        return
    click.echo(f"sensors of {s.name}: sigma {model.sigma:g} microstrain, {model.n_gauges} gauges, "
               f"{model.n_realisations} realisations per state ({conf.source})")
    click.echo(f"  accuracy     {conf.accuracy:.4f}")
    click.echo(f"  accuracy_z1  {conf.accuracy_z1:.4f}")
    click.echo(f"  accuracy_z2  {conf.accuracy_z2:.4f}")
    step = model.level_step
    click.echo("  level        " + " ".join(f"{i * step:5.1f}" for i in range(model.levels)))
    click.echo("  z1 by level  " + " ".join(f"{v:5.2f}" for v in conf.accuracy_z1_by_level))
    click.echo("  z2 by level  " + " ".join(f"{v:5.2f}" for v in conf.accuracy_z2_by_level))
    if out_dir is not None:
        click.echo(f"wrote {out_dir / 'sensors.json'} , {out_dir / 'confusion.svg'}")


def _belief_items(values: tuple[str, ...]) -> list[tuple[int, int, float]]:
    out = []
    for v in values:
        try:
            levels, p = v.split("=")
            i1, i2 = (int(x) for x in levels.split(","))
            out.append((i1, i2, float(p)))
        except ValueError:
            raise UsageError(f"--belief {v!r}: write Z1,Z2=P, e.g. 0,1=0.25 (damage levels and a probability)") from None
    return out


@main.command()
@click.argument("scenario", required=False)
@click.option("--horizon", type=click.IntRange(0), default=70, show_default=True, help="Steps to predict.")
@click.option("--times", help="Times of the heatmaps, comma separated (default: 0, horizon/2, horizon).")
@click.option("--belief", "beliefs", multiple=True, metavar="Z1,Z2=P",
              help="Initial digital-state distribution (repeatable; default: the scenario's initial damage).")
@click.option("--q-gen", type=click.FloatRange(0, 1, min_open=True, max_open=True), help="q_gen of the prediction.")
@click.option("--q-agg", type=click.FloatRange(0, 1, min_open=True, max_open=True), help="q_agg of the prediction.")
@click.option("--param", "params", multiple=True, metavar="NAME=Q", help="Any parameter's value (repeatable).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Folder for prediction.json and prediction.svg (default: reports/out/predict-NAME-TIMESTAMP).")
@guarded
def predict(scenario, horizon, times, beliefs, q_gen, q_agg, params, out_dir):
    """Propagate the digital state's distribution HORIZON steps ahead under the current policy (the
    min expected cost scheduler at q; default q: the scenario's estimator of its priors).

    The paper's figure: twinguard predict paper_map --belief 0,0=0.75 --belief 0,1=0.25 --q-gen 0.02 --q-agg 0.10
    """
    from verifier import risk
    from verifier.prediction import parse_belief, predict_mission, write_prediction

    s = load_scenario(scenario)
    q = _probabilities(_pairs(params, "--param"), "--param")
    unknown = sorted(set(q) - set(s.parameters))
    if unknown:
        raise UsageError(f"--param {', '.join(unknown)}: not a parameter of {s.name}",
                         hint=f"parameters: {', '.join(s.parameters)}")
    for name, v in (("q_gen", q_gen), ("q_agg", q_agg)):
        if v is not None:
            if name in q and q[name] != v:
                raise UsageError(f"--{name.replace('_', '-')} {v} and --param {name}={q[name]} disagree")
            q[name] = v
    for name, p in s.parameters.items():
        if name not in q:
            q[name] = float(risk.estimate(risk.Beta(p.prior.alpha, p.prior.beta), s.verify.estimator,
                                          alpha=s.verify.alpha, epsilon=s.verify.epsilon))
    if times is None:
        at = sorted({0, horizon // 2, horizon})
    else:
        try:
            at = [int(x) for x in times.split(",") if x.strip()]
        except ValueError:
            at = None
        if not at:
            raise UsageError(f"--times {times!r}: give whole steps separated by commas, e.g. 0,35,70")
    if out_dir is None:
        out_dir = DEFAULT_OUT / f"predict-{s.name}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    click.echo(f"[twinguard] building {s.name} and its min-cost policy at "
               + ", ".join(f"{k}={v:.4g}" for k, v in q.items()) + " ...", err=True)
    result = predict_mission(s, q, parse_belief(_belief_items(beliefs), s), horizon, out_dir)
    paths = write_prediction(result, out_dir, at)
    lv = result["expected_level"]
    click.echo(f"prediction of {s.name} over {horizon} steps ({result['model']['states']} states)")
    for t in at:
        click.echo(f"  t={t:3d}: expected damage z1 {lv[t][0] * 0.1:.3f}, z2 {lv[t][1] * 0.1:.3f}; "
                   f"P(wing failed) {result['failure_probability'][t]:.4f}")
    click.echo(f"  network (paper's DBN with the chain's policy) vs chain: max L1 difference "
               f"{result['max_network_difference']:.2e}")
    click.echo(f"wrote {paths[0]} , {paths[1]}")


@main.command()
@click.argument("run_dir", type=click.Path(path_type=Path))
@click.option("--html/--no-html", default=True, show_default=True, help="Write report.html and its figures.")
@click.option("--md/--no-md", default=True, show_default=True, help="Write report.md.")
@guarded
def report(run_dir, html, md):
    """Re-render the report of a stored run (a `verify --out` folder or a `monitor` log's folder) from
    its report.json / mission.jsonl alone: same inputs, byte-identical report."""
    from verifier.htmlreport import render_run

    if not (html or md):
        raise UsageError("nothing to write", hint="leave out --no-html or --no-md")
    for p in render_run(run_dir, html=html, md=md):
        click.echo(f"wrote {p}")


@main.command("scenarios")
def scenarios():
    """List the bundled scenarios."""
    for name in bundled_scenarios():
        click.echo(name)


if __name__ == "__main__":
    main()
