"""Commands on files: generate (scenario -> PRISM), inspect (a PRISM file, or the model a scenario
renders to), report (re-render a stored run), scenarios (the bundled ones)."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import click

from twinguard.generator import bundled_scenarios, load_scenario, render_model
from twinguard.verifier.core import schemas
from twinguard.verifier.core.errors import UsageError

from . import _progress
from ._common import (
    force_option,
    guarded,
    is_scenario_arg,
    isolated,
    json_option,
    load,
    max_states_option,
    out_option,
    pairs,
    scenario_path,
    time_limit_option,
)
from ._format import format_description
from ._main import main


@main.command(short_help="Render a scenario to NAME.prism and NAME.props.")
@click.argument("scenario", required=False)
@out_option("Folder for NAME.prism and NAME.props.", default=Path("."), show_default=True)
@force_option
@json_option("Print the written files as JSON: {\"scenario\", \"source\", \"prism\", \"props\"}.")
@guarded
def generate(scenario, out_dir, force, as_json):
    """Render SCENARIO (a bundled name such as uav_delivery, the default, or a .toml file) to
    OUT/NAME.prism (the parametric MDP) and OUT/NAME.props (the properties twinguard checks). An
    existing NAME.prism or NAME.props that twinguard did not write is not replaced (unless --force).

    Exit codes: 0 written, 2 bad input."""
    from twinguard.generator import write_model

    s = load(scenario)
    prism, props = write_model(s, out_dir, force=force)
    if as_json:
        click.echo(
            json.dumps({"scenario": s.name, "source": s.path, "prism": str(prism), "props": str(props)}, indent=2)
        )
    else:
        click.echo(f"wrote {prism}\nwrote {props}")


@main.command(short_help="Describe a PRISM file (or a scenario's model): constants, variables, labels, size.")
@click.argument("target", metavar="FILE.prism|SCENARIO")
@click.option(
    "--const",
    "consts",
    multiple=True,
    metavar="NAME=VALUE",
    help="Define a constant (repeatable); applied everywhere, variable ranges included.",
)
@json_option("Machine-readable output (schema twinguard.inspect/1).")
@click.option("--no-build", is_flag=True, help="Do not build the model (no state counts).")
@max_states_option
@time_limit_option
@_progress.output_options
@guarded
def inspect(target, consts, as_json, no_build, max_states, time_limit):
    """Describe a PRISM file: constants (defined or not), parameters, modules and variables with
    their ranges, labels as written, reward structures and the built size. A scenario (a bundled
    name or a .toml file) is rendered first and its model described.

    Exit codes: 0 described, 2 bad input (a parse error prints FILE:LINE:COL, the line and a caret)."""
    from twinguard.verifier.storm import describe

    constants = pairs(consts, "--const")
    scenario = None
    if is_scenario_arg(target):
        scenario = load(target)
        if not as_json:
            _progress.say(
                f"{target} is a scenario file: describing the PRISM model it renders to "
                f"(`twinguard generate {target}` writes it)"
                if target.endswith(".toml")
                else f"{target} is a bundled scenario: describing the PRISM model it renders to"
            )
    with tempfile.TemporaryDirectory(prefix="twinguard-inspect-") as tmp:
        if scenario is not None:
            path = Path(tmp) / f"{scenario.name}.prism"
            path.write_text(render_model(scenario), encoding="utf-8")
        else:
            path = Path(target)
            if path.is_dir():
                raise UsageError(f"{target} is a folder", hint="give a PRISM file (.prism, .nm, .pm) or a scenario")
        d = isolated(
            describe,
            path,
            constants,
            with_size=not no_build,
            max_states=max_states,
            what=f"inspecting {target}",
            file=str(path),
            time_limit=time_limit,
        )
    if scenario is not None:
        d["file"] = f"{scenario.name}.prism"
        d["scenario"] = scenario.path
    d = {"schema": schemas.INSPECT, **d}
    click.echo(json.dumps(d, indent=2) if as_json else format_description(d))


@main.command(short_help="Re-render the report of a stored run (report.html, report.md).")
@click.argument("run_dir", type=click.Path(path_type=Path))
@click.option("--html/--no-html", default=True, show_default=True, help="Write report.html and its figures.")
@click.option("--md/--no-md", default=True, show_default=True, help="Write report.md.")
@json_option("Print the written files as JSON: {\"run\", \"written\": [...]}.")
@guarded
def report(run_dir, html, md, as_json):
    """Re-render the report of a stored run from the JSON documents in it, into the same folder
    (RUN_DIR is where it writes): the folder of `twinguard verify`, `twinguard monitor` (or its
    mission log), `twinguard campaign` or `twinguard sweep`.

    Exit codes: 0 written, 2 bad input."""
    from twinguard.reports import render_run

    if not (html or md):
        raise UsageError("nothing to write", hint="leave out --no-html or --no-md")
    written = render_run(run_dir, html=html, md=md)
    if as_json:
        click.echo(json.dumps({"run": str(run_dir), "written": [str(p) for p in written]}, indent=2))
    else:
        for p in written:
            click.echo(f"wrote {p}")


@main.command("scenarios", short_help="List the bundled scenarios with their descriptions.")
@json_option("Print [{\"name\", \"model\", \"description\", \"path\"}, ...] as JSON.")
@guarded
def scenarios(as_json):
    """List the bundled scenarios, each name with its description (any of them is a SCENARIO
    argument); --json also gives each one's model and path.

    Exit codes: 0."""
    rows = []
    for name in bundled_scenarios():
        s = load_scenario(scenario_path(name))
        rows.append({"name": s.name, "model": s.model, "description": s.description, "path": s.path})
    if as_json:
        click.echo(json.dumps(rows, indent=2))
        return
    width = max(len(r["name"]) for r in rows)
    for r in rows:
        click.echo(f"{r['name']:{width}s}  {r['description'] or '(' + r['model'] + ')'}")
