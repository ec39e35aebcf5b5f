"""``twinguard explain``: why a verdict -- the most probable crash paths of the scheduler a verify run
(or a mission step) is about, the crash probability by state, and for a violated verdict a witness
that Storm checks on its own."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from twinguard.verifier.core import schemas
from twinguard.verifier.core.errors import CertificateError, UsageError
from twinguard.verifier.core.jsonread import loads
from twinguard.verifier.core.options import DEFAULT_PATHS, DEFAULT_PRECISION
from twinguard.verifier.core.runs import json_safe

from ._common import force_option, guarded, isolated, json_option, max_states_option, pairs, time_limit_option
from ._main import main


@main.command(short_help="Why a verdict: the k most probable crash paths, the critical states, a witness.")
@click.argument("run_dir", metavar="RUN_DIR", type=click.Path(path_type=Path))
@click.option(
    "-k",
    "k",
    type=click.IntRange(1, 1000),
    default=DEFAULT_PATHS,
    show_default=True,
    help="How many of the most probable crash paths to list.",
)
@click.option(
    "--step",
    "step",
    type=click.IntRange(0),
    metavar="T",
    help="A mission run: explain the plan flown at step T (at the logged state and estimates).",
)
@click.option(
    "-o",
    "--out",
    "out_file",
    type=click.Path(dir_okay=False, path_type=Path),
    metavar="FILE",
    help="Write the explanation here [default: RUN_DIR/explanation.json, or RUN_DIR/explanation-tT.json].",
)
@click.option(
    "--model",
    "model",
    type=click.Path(dir_okay=False, path_type=Path),
    metavar="FILE.prism",
    help="A verify run's model [default: the NAME.prism beside report.json, else the file verify was given].",
)
@click.option(
    "--const", "consts", multiple=True, metavar="NAME=VALUE", help="A constant of the run's PRISM file (repeatable)."
)
@click.option(
    "--precision",
    type=click.FloatRange(0, 1, min_open=True, max_open=True),
    default=DEFAULT_PRECISION,
    show_default=True,
    help="Relative precision of Storm's sound value iteration.",
)
@max_states_option
@time_limit_option
@force_option
@json_option("Print the explanation (twinguard.explanation/1) on stdout.")
@guarded
def explain(run_dir, k, step, out_file, model, consts, precision, max_states, time_limit, force, as_json):
    """Explain the verdict of RUN_DIR: a folder of `twinguard verify` (the scheduler its verdict is
    about, at the run's estimates, from its start), or with --step T a folder of `twinguard monitor`
    (the plan flown at step T: from the logged policy map where that map is the step's and covers
    every state the plan reaches, else re-planned by Storm at the logged estimates and state, as
    `verify --param ... --from-state ...` would; the explanation says which).

    It lists the k most probable paths into a crash state with their exact probabilities, the
    share of the crash probability they cover, the critical states (expected visits x one-step
    crash probability, summing to the crash probability) and, for a violated verdict, a witness: a
    set of states on which Storm proves the safety below p on the sub-model alone (every other
    successor redirected to a safe sink). `twinguard report RUN_DIR` then adds the explanation to
    the run's report.

    Exit codes: 0 explained, 2 bad input, 4 Storm failure or a certificate disagreement (a sum of
    critical masses outside Storm's bounds, a path probability Storm and the exact product disagree
    on, a violated verdict whose witness Storm does not confirm).
    """
    from twinguard.verifier.planning.explain import write_explanation
    from twinguard.verifier.planning.explain_runs import (
        EXPLANATION,
        explain_mission_step,
        explain_verify_run,
        step_file,
    )
    from twinguard.verifier.planning.mission_step import mission_log

    if model is not None and not model.is_file():
        raise UsageError(f"{model}: no such PRISM file", hint="--model FILE.prism")
    if not run_dir.is_dir():
        raise UsageError(f"{run_dir}: no such run folder", hint="give the --out folder of verify or monitor")
    verify_run = (run_dir / "report.json").is_file()
    if step is None:
        if not verify_run:
            mission_log(run_dir)  # a mission folder (or an error naming what the folder lacks)
            raise UsageError(f"{run_dir} is a mission run: say which step to explain", hint="--step T")
        target = out_file or run_dir / EXPLANATION
        doc = isolated(
            explain_verify_run,
            run_dir,
            k=k,
            model=model,
            constants=pairs(consts, "--const"),
            precision=precision,
            what=f"explaining {run_dir}",
            file=str(run_dir),
            max_states=max_states,
            time_limit=time_limit,
        )
    else:
        if verify_run:
            raise UsageError(f"{run_dir} is a verify run: --step is for a mission's folder")
        if consts or model:
            raise UsageError("--const and --model are for a verify run; a mission's folder holds its model")
        target = out_file or run_dir / step_file(step)
        doc = isolated(
            explain_mission_step,
            run_dir,
            step,
            k=k,
            precision=precision,
            what=f"explaining step {step} of {run_dir}",
            file=str(run_dir),
            max_states=max_states,
            time_limit=time_limit,
        )
    _check_target(target, force)
    write_explanation(target, doc)
    if as_json:
        click.echo(json.dumps(json_safe(doc), indent=2))
    else:
        click.echo(text(doc, target))
    witness = doc.get("witness")
    if isinstance(witness, dict) and not witness.get("confirmed"):
        raise CertificateError(
            f"the verdict is violated, but Storm does not confirm the witness on its sub-model "
            f"(safety in [{witness['safety']['lower']:.6g}, {witness['safety']['upper']:.6g}]); see {target}"
        )
    sys.exit(0)


def _check_target(path: Path, force: bool) -> None:
    """Replace only an explanation twinguard wrote (unless --force)."""
    if not path.exists() or force:
        return
    try:
        ok = loads(path.read_text(encoding="utf-8")).get("schema") == schemas.EXPLANATION
    except (OSError, ValueError, AttributeError, RecursionError):
        ok = False
    if not ok:
        raise UsageError(f"{path} exists and is not an explanation twinguard wrote", hint="use --force to replace it")


def _state(d: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in d.items())


def _bounds(b: dict | None, fmt: str = ".6g") -> str:
    if not b:
        return "n/a"
    return f"{b['value']:{fmt}} in [{b['lower']:{fmt}}, {b['upper']:{fmt}}]"


def text(doc: dict, target: Path) -> str:
    """The explanation as a few lines of text."""
    s = doc["subject"]
    sched = s["scheduler"]
    what = f"step t={s['step']}" if s.get("step") is not None else "the verdict"
    lines = [
        f"explanation of {what}: the {sched.get('objective') or ''} scheduler of {s['model']} "
        f"from {_state(s['from_state'])}",
        f"  scheduler: {sched['source']}",
        f"  safety P[!crash U goal] {_bounds(doc['safety'])} against p = {doc['threshold']:g}: {doc['verdict']}",
        f"  crash probability {_bounds(doc['crash_probability'])}",
    ]
    cov = doc["coverage"]
    share = f", {100 * cov['share']['value']:.4g} % of the crash probability" if cov.get("share") else ""
    lines.append(f"{len(doc['paths'])} most probable crash paths (k = {doc['k']}){share}:")
    for i, p in enumerate(doc["paths"], 1):
        acts = [st["action"] for st in p["steps"]]
        shown = " ".join(acts if len(acts) <= 8 else acts[:4] + ["..."] + acts[-3:])
        lines.append(f"  {i}. {p['probability']['value']:.4g} in {len(acts)} steps: {shown} -> {_state(p['end'])}")
    crit = doc["critical_states"]
    if crit.get("certified"):
        lines.append(f"critical states: {crit['states']} with crash mass, in all {_bounds(crit['total'])}; the most:")
        for c in crit["listed"][:5]:
            share = f" ({100 * c['share']:.3g} %)" if c.get("share") is not None else ""
            lines.append(f"  {_state(c['state'])}: {c['mass']['value']:.4g}{share}")
    else:
        lines.append(f"critical states: {crit.get('note', 'not computed')}")
    w = doc.get("witness")
    if w:
        lines.append(
            f"witness ({w['scope']}, {w['size']} states, confirmed by Storm: {'yes' if w['confirmed'] else 'NO'}):"
        )
        lines.append(f"  {w['claim']}")
    else:
        lines.append(f"witness: none ({doc.get('witness_note')})")
    lines.append(f"written: {target}")
    return "\n".join(lines)
