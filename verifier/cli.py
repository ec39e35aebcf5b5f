"""The ``twinguard`` command line: generate, inspect, verify."""

from __future__ import annotations

import functools
import json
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
    lines.append(f"report: {paths[0]} , {paths[1]}")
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
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Report folder (default: reports/out/NAME-TIMESTAMP).")
@click.option("--json", "as_json", is_flag=True, help="Print the JSON report on stdout.")
@guarded
def verify(target, estimator, alpha, epsilon, threshold, mode, q_gen, q_agg, params, consts, properties,
           goal_label, crash_label, done_label, reward, precision, out_dir, as_json):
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
    if as_json:
        from verifier.report import _json_safe
        click.echo(json.dumps(_json_safe(report), indent=2))
    else:
        click.echo(_summary(report, paths))
    sys.exit(EXIT_CODES[report["verdict"]])


@main.command("scenarios")
def scenarios():
    """List the bundled scenarios."""
    for name in bundled_scenarios():
        click.echo(name)


if __name__ == "__main__":
    main()
