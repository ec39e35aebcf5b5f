"""``twinguard export``: the instantiated model, or a stored scheduler's induced chain, as Storm's
DRN, Graphviz dot or PRISM's explicit files, for other tools to load."""

from __future__ import annotations

import json
from pathlib import Path

import click

from twinguard.verifier.core.options import EXPORT_FORMATS, RISK_MEASURES

from . import _progress
from ._common import (
    fixed_values,
    force_option,
    guarded,
    integers,
    is_scenario_arg,
    isolated,
    json_option,
    load,
    max_states_option,
    pairs,
    q_options,
    time_limit_option,
)
from ._main import main


@main.command(short_help="Write the instantiated model, or a scheduler's induced chain, as DRN, dot or PRISM files.")
@click.argument("model", metavar="[SCENARIO|FILE.prism]", required=False)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(EXPORT_FORMATS),
    default="drn",
    show_default=True,
    help="drn: Storm's explicit format (storm --explicit-drn, stormpy.build_model_from_drn); dot: Graphviz; "
    "prism-explicit: PRISM's .tra/.lab/.sta and a .NAME.trew (.srew for a chain) per reward structure.",
)
@click.option(
    "-o",
    "--out",
    "out",
    type=click.Path(dir_okay=False, path_type=Path),
    help="The file to write (for prism-explicit the base name of its files) "
    "[default: NAME.drn, NAME.dot or NAME.tra ... in the current folder; NAME-chain with --scheduler].",
)
@q_options
@click.option(
    "--const", "consts", multiple=True, metavar="NAME=VALUE", help="Define a constant of the PRISM file (repeatable)."
)
@click.option(
    "--estimator",
    type=click.Choice(RISK_MEASURES + ("fixed",)),
    help="How a scenario's parameters are instantiated [default: the scenario's [verify] estimator; a PRISM "
    "file: the values given, or the settings of the .props beside it].",
)
@click.option("--alpha", type=click.FloatRange(0, 1, min_open=True), help="VaR/CVaR tail level.")
@click.option("--epsilon", type=click.FloatRange(0, 0.5, min_open=True), help="Worst case = the 1-epsilon quantile.")
@click.option(
    "--scheduler",
    type=click.Path(dir_okay=False, path_type=Path),
    metavar="SCHEDULER.json",
    help="Export the chain this scheduler (a scheduler*.json of verify) induces on the model, from its start.",
)
@click.option("--from-state", "from_state", metavar="VAR=N,...", help="Start from this state, e.g. x=3,y=1.")
@force_option
@json_option("Print what was written as JSON: {\"files\", \"format\", \"states\", \"values\", ...}.")
@max_states_option
@time_limit_option
@_progress.output_options
@guarded
def export(
    model,
    fmt,
    out,
    q_gen,
    q_agg,
    params,
    consts,
    estimator,
    alpha,
    epsilon,
    scheduler,
    from_state,
    force,
    as_json,
    max_states,
    time_limit,
):
    """Write SCENARIO|FILE.prism (a scenario, by default uav_delivery, or a PRISM file) instantiated at the values
    verify uses, or with --scheduler the chain a stored scheduler induces on it, to a file other tools
    load: `storm --explicit-drn FILE.drn`, `prism -importmodel FILE.tra,lab,sta` (with the reward
    file), `dot -Tsvg FILE.dot`.

    Exit codes: 0 written, 2 bad input, 4 Storm failure."""
    from twinguard.verifier.planning.export import ExportOptions
    from twinguard.verifier.planning.export import export as export_model

    scenario = load(model) if model is None or is_scenario_arg(model) else None
    source = scenario if scenario is not None else Path(model)
    if scenario is None and not source.is_file():
        from twinguard.verifier.core.errors import UsageError

        raise UsageError(f"{model}: no such scenario or PRISM file")
    opts = ExportOptions(
        format=fmt,
        constants=pairs(consts, "--const"),
        fixed=fixed_values(q_gen, q_agg, params),
        estimator=estimator,
        alpha=alpha,
        epsilon=epsilon,
        scheduler=scheduler,
        state=integers(pairs((from_state,), "--from-state"), "--from-state") if from_state else None,
        force=force,
    )
    info = isolated(
        export_model,
        source,
        out,
        opts,
        what=f"exporting {model or 'uav_delivery'}",
        file=None if scenario is not None else str(source),
        max_states=max_states,
        time_limit=time_limit,
    )
    if as_json:
        click.echo(json.dumps(info, indent=2))
        return
    click.echo(
        f"{info['what']}: {info['states']} states, {info['transitions']} transitions, "
        f"{info['choices']} choices, at {', '.join(f'{k}={v:g}' for k, v in info['values'].items()) or 'no parameters'}"
    )
    for path in info["files"]:
        click.echo(f"wrote {path}")
