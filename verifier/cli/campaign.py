"""``twinguard campaign``: many seeded missions of one scenario and their statistics."""

from __future__ import annotations

import json
from pathlib import Path
import sys

import click

from generator import load_scenario
from verifier.core.files import prepare_run_folder, write_text
from verifier.core.runs import json_safe, run_folder

from ._common import force_option, guarded, max_states_option
from ._format import campaign_table
from ._main import main
from .mission import _build_monitor_options, _monitor_options


@main.command()
@click.argument("scenario", required=False)
@_monitor_options
@click.option("--runs", type=click.IntRange(1), default=20, show_default=True, help="Number of missions.")
@click.option("--seed", "seed0", type=click.IntRange(0), default=0, show_default=True,
              help="Seed of the first mission; mission i uses seed + i.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Folder for the mission logs and campaign.json (default: reports/out/campaign-NAME-TIMESTAMP); "
                   "an existing folder resumes the campaign.")
@max_states_option
@force_option
@click.option("--json", "as_json", is_flag=True, help="Print campaign.json on stdout.")
@guarded
def campaign(scenario, runs, seed0, out_dir, max_states, force, as_json, **shared):
    """Fly RUNS seeded missions of SCENARIO and report the mean and 95 % confidence intervals of the
    cost reduction, the crash rate and the final posterior error."""
    from verifier import monitor as mon

    opts, _ = _build_monitor_options(shared, seed=seed0)
    s = load_scenario(scenario)
    if out_dir is None:
        out_dir = run_folder(s.name, "campaign")
    prepare_run_folder(out_dir, "campaign", force=force, inputs=(s.path,))
    mm = mon.MissionModel(s, out_dir, opts.precision, max_states, force=force)
    settings = opts.resolve(s, mm.parameters)
    with click.progressbar(length=runs, label=f"{runs} missions of {s.name}", file=sys.stderr, show_pos=True) as bar:
        result = mon.campaign(mm, settings, runs, seed0, out_dir, progress=lambda i, summ: bar.update(1))
    path = out_dir / "campaign.json"
    write_text(path, json.dumps(json_safe(result), indent=2) + "\n")
    if as_json:
        click.echo(json.dumps(json_safe(result), indent=2))
    else:
        click.echo(campaign_table(result, path))
