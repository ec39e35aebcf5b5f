"""Commands on files: generate (scenario -> PRISM), inspect (a PRISM file), report (re-render a
stored run), scenarios (the bundled ones)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from generator import bundled_scenarios, load_scenario, write_model
from verifier.core.errors import UsageError

from ._common import force_option, guarded, isolated, max_states_option, pairs, time_limit_option
from ._format import format_description
from ._main import main


@main.command()
@click.argument("scenario", required=False)
@click.option("-o", "--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("."),
              show_default=True, help="Folder for NAME.prism and NAME.props.")
@force_option
@guarded
def generate(scenario, out_dir, force):
    """Render SCENARIO (a .toml file or a bundled name; default uav_delivery) to PRISM. An existing
    NAME.prism or NAME.props that twinguard did not write is not replaced (unless --force)."""
    s = load_scenario(scenario)
    prism, props = write_model(s, out_dir, force=force)
    click.echo(f"wrote {prism}\nwrote {props}")


@main.command()
@click.argument("prism_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--const", "consts", multiple=True, metavar="NAME=VALUE", help="Define a constant (repeatable).")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
@click.option("--no-build", is_flag=True, help="Do not build the model (no state counts).")
@max_states_option
@time_limit_option
@guarded
def inspect(prism_file, consts, as_json, no_build, max_states, time_limit):
    """Describe a PRISM file: constants, parameters, variables, labels, rewards, built size."""
    from verifier.storm import describe

    d = isolated(describe, prism_file, pairs(consts, "--const"), with_size=not no_build, max_states=max_states,
                 what=f"inspecting {prism_file}", file=str(prism_file), time_limit=time_limit)
    click.echo(json.dumps(d, indent=2) if as_json else format_description(d))


@main.command()
@click.argument("run_dir", type=click.Path(path_type=Path))
@click.option("--html/--no-html", default=True, show_default=True, help="Write report.html and its figures.")
@click.option("--md/--no-md", default=True, show_default=True, help="Write report.md.")
@guarded
def report(run_dir, html, md):
    """Re-render the report of a stored run (a `verify --out` folder or a `monitor` log's folder) from
    its report.json / mission.jsonl alone: same inputs, byte-identical report."""
    from reports import render_run

    if not (html or md):
        raise UsageError("nothing to write", hint="leave out --no-html or --no-md")
    for p in render_run(run_dir, html=html, md=md):
        click.echo(f"wrote {p}")


@main.command("scenarios")
def scenarios():
    """List the bundled scenarios."""
    for name in bundled_scenarios():
        click.echo(name)
