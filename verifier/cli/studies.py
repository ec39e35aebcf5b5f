"""``twinguard campaign`` (many seeded missions of one scenario and their statistics) and
``twinguard sweep`` (the grid of campaigns over scenario fields), on a Dask cluster."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Literal

import click

from twinguard.verifier.core.runs import json_safe, run_folder

from ._common import force_option, guarded, max_states_option, run_folder_scope
from ._format import campaign_table
from ._main import main
from ._monitor_options import build_monitor_options, monitor_options
from ._progress import output_options, progress, warn
from ._twin_options import target_options, twin_options

if TYPE_CHECKING:
    from twinguard.verifier.campaign import Progress as CampaignProgress


def _cluster_options(f):
    """Where the missions fly."""
    f = click.option(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="Run on an existing Dask cluster (`dask scheduler`, `dask worker ADDRESS`); its workers "
        "must see the scenario file at the same path (one machine or a shared file system).",
    )(f)
    return click.option(
        "--workers",
        type=click.IntRange(0),
        help="Worker processes of a local Dask cluster (default: the machine's cores); 0 flies "
        "the missions one after another in this process.",
    )(f)


def cluster_of(workers: int | None, scheduler: str | None):
    """The cluster of --workers / --scheduler: a Cluster, or None (in this process)."""
    from twinguard.verifier.campaign import Cluster

    if workers == 0 and scheduler is None:
        return None
    return Cluster(workers=workers, scheduler=scheduler)


class _Reporter:
    """Progress of the missions, in the steps flown over all of them against the expected steps of
    all (each mission sized as the monitor's bar is): a bar on a terminal; off it about LINES lines
    over the campaign -- the first at its first step, before any mission ends -- and one per
    finished mission (twinguard.verifier.cli._progress)."""

    LINES = 20

    def __init__(self, total: int, label: str) -> None:
        self.total, self.label = total, label
        self.bar = progress(None, f"{self.label}, steps", unit="step", lines=self.LINES)
        self.seen: int | None = None

    def __enter__(self) -> _Reporter:
        self.bar.__enter__()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> Literal[False]:
        self.bar.__exit__(kind, error, trace)
        return False

    def __call__(self, p: CampaignProgress) -> None:
        finished = p.done + p.failed
        if p.expected != self.bar.total:
            self.bar.resize(p.expected)
        if self.seen is None:  # the first report: missions finished by an earlier run
            self.bar.start_at(p.steps)
            self.seen = finished
        ended = finished > self.seen
        if p.steps != self.bar.done or ended:
            message = f"{p.done}/{p.total} missions done, {p.running} running, {p.failed} failed"
            self.bar.advance(
                message + (f"; {p.last}" if ended and p.last else ""), n=p.steps - self.bar.done, line=ended
            )
            self.seen = finished


def _flown(pattern: str):
    """What a failed campaign or sweep keeps of the folder it created: its mission logs, if any
    (re-running resumes them); a run that failed before its first mission leaves no folder."""
    return lambda folder: any(folder.glob(pattern))


def _notes(results) -> None:
    for r in results:
        for note in r.notes:
            warn(f"note: {note}")
        for f in r.failures:
            warn(f"error: mission seed {f.seed} of {r.doc['scenario']} ({r.path.parent}): {f.error}")


@main.command(short_help="Fly many seeded missions on a Dask cluster: cost reduction, goal and crash rates (95 % CIs).")
@click.argument("scenario", required=False, metavar="[SCENARIO|MODEL.prism]")
@monitor_options
@twin_options
@click.option("--runs", type=click.IntRange(1), default=20, show_default=True, help="Number of missions.")
@click.option(
    "--seed",
    "seed0",
    type=click.IntRange(0),
    default=0,
    show_default=True,
    help="Seed of the first mission; mission i uses seed + i.",
)
@click.option(
    "-o",
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="Folder for the mission logs and campaign.json (default: reports/out/campaign-NAME-TIMESTAMP); "
    "an existing folder resumes the campaign.",
)
@_cluster_options
@max_states_option
@force_option
@output_options
@click.option("--html/--no-html", default=True, show_default=True, help="Also write report.html with the figures.")
@click.option("--json", "as_json", is_flag=True, help="Print campaign.json on stdout.")
@guarded
def campaign(scenario, runs, seed0, out_dir, workers, scheduler, max_states, force, html, as_json, **shared):
    """Fly RUNS seeded missions of SCENARIO (or of a PRISM model with its --twin or its options, as
    monitor takes them) on a Dask cluster and report the mean and 95 % confidence intervals of the
    cost reduction, the goal and crash rates and the final posterior error.

    Each worker builds the model once; every mission's log (mission-seedN.jsonl) and campaign.json
    are the same whatever the number of workers. Re-running with the same --out flies only the
    missions without a finished log.

    \b
    Exit codes: 0 every mission reached its goal without alert, 1 some mission crashed, 5 no crash
    but some mission raised an alert, 6 unfinished (a mission cut short by --steps, or lost with its
    workers: re-run with the same --out to fly it), 2 bad input, 4 a Storm or certificate failure.
    """
    from twinguard.verifier.api.mission import inputs_of, mission_target
    from twinguard.verifier.campaign import run_campaign

    target = target_options(shared)
    opts, _ = build_monitor_options(shared, seed=seed0)
    s = mission_target(scenario, **target)
    if out_dir is None:
        out_dir = run_folder(s.name, "campaign")
    cluster = cluster_of(workers, scheduler)
    with run_folder_scope(out_dir, "campaign", force=force, inputs=inputs_of(s), keep=_flown("mission-seed*.jsonl")):
        with _Reporter(runs, f"{runs} missions of {s.name}") as tell:
            if cluster is None:
                result = run_campaign(s, opts, runs, seed0, out_dir, max_states, force=force, tell=tell)
            else:
                with cluster:
                    result = run_campaign(
                        s, opts, runs, seed0, out_dir, max_states, cluster=cluster, force=force, tell=tell
                    )
        _notes([result])
        if html:
            from twinguard.reports import render_run

            render_run(result.path.parent)
    if as_json:
        click.echo(json.dumps(json_safe(result.doc), indent=2))
    else:
        click.echo(campaign_table(result.doc, result.path))
        if html:
            click.echo(f"report: {result.path.parent / 'report.html'}")
    sys.exit(result.exit_code)


@main.command(short_help="A campaign for every configuration of a grid over scenario fields (--set KEY=V1,V2).")
@click.argument("scenario", required=False, metavar="SCENARIO|MODEL.prism")
@click.option(
    "--set",
    "sets",
    multiple=True,
    metavar="KEY=V1,V2,...",
    required=True,
    help="A scenario field and the values it takes (repeatable: the grid is every combination), "
    "e.g. --set failure.cost=1000,3000 --set verify.threshold=0.85,0.9; a PRISM model's twin fields, "
    "e.g. --set constants.N=8,12 --set parameters.q_slip.prior.beta=10,20.",
)
@monitor_options
@twin_options
@click.option("--runs", type=click.IntRange(1), default=20, show_default=True, help="Missions per configuration.")
@click.option(
    "--seed",
    "seed0",
    type=click.IntRange(0),
    default=0,
    show_default=True,
    help="Seed of every configuration's first mission; mission i uses seed + i.",
)
@click.option(
    "-o",
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="Folder of the sweep (default: reports/out/sweep-NAME-TIMESTAMP); an existing one resumes it.",
)
@_cluster_options
@max_states_option
@force_option
@output_options
@click.option("--html/--no-html", default=True, show_default=True, help="Also write report.html with the figures.")
@click.option("--json", "as_json", is_flag=True, help="Print sweep.json on stdout.")
@guarded
def sweep(scenario, sets, runs, seed0, out_dir, workers, scheduler, max_states, force, html, as_json, **shared):
    """Fly a campaign of RUNS missions for every configuration of the grid over SCENARIO's fields
    (each value validated like the scenario file itself), all on one Dask cluster, into one folder
    with sweep.json: per configuration the campaign's statistics with their confidence intervals.

    \b
    Exit codes: the most serious of the configurations' campaign codes -- 0 every mission reached
    its goal without alert, 1 some mission crashed, 5 no crash but an alert, 6 unfinished (re-run
    with the same --out), 2 bad input, 4 a Storm or certificate failure.
    """
    from twinguard.generator.twin import Twin
    from twinguard.verifier.api.mission import inputs_of, mission_target
    from twinguard.verifier.campaign import parse_sets, run_sweep

    axes = parse_sets(sets)
    target = target_options(shared)
    opts, named = build_monitor_options(shared, seed=seed0)
    named.discard("seed")
    s = mission_target(scenario, **target)
    swept = s if isinstance(s, Twin) else s.path
    if out_dir is None:
        out_dir = run_folder(s.name, "sweep")
    n = 1
    for _, vals in axes:
        n *= len(vals)
    cluster = cluster_of(workers, scheduler)
    with run_folder_scope(out_dir, "sweep", force=force, inputs=inputs_of(s), keep=_flown("*/mission-seed*.jsonl")):
        with _Reporter(n * runs, f"{n} configurations x {runs} missions of {s.name}") as tell:
            if cluster is None:
                result = run_sweep(
                    swept, axes, opts, runs, seed0, out_dir, max_states, given=named, force=force, tell=tell
                )
            else:
                with cluster:
                    result = run_sweep(
                        swept,
                        axes,
                        opts,
                        runs,
                        seed0,
                        out_dir,
                        max_states,
                        given=named,
                        cluster=cluster,
                        force=force,
                        tell=tell,
                    )
        _notes(result.results)
        if html:
            from twinguard.reports import render_run

            render_run(result.path.parent)
    if as_json:
        click.echo(json.dumps(json_safe(result.doc), indent=2))
    else:
        click.echo(sweep_table(result.doc, result.path))
        if html:
            click.echo(f"report: {result.path.parent / 'report.html'}")
    sys.exit(result.exit_code)


def sweep_table(doc: dict, path) -> str:
    """One line per configuration: its values, the reductions and the rates with their intervals."""

    def ci(d):
        if d["mean"] is None:
            return "n/a"
        return f"{d['mean']:.1f}" + (f" [{d['ci95'][0]:.1f}, {d['ci95'][1]:.1f}]" if d["ci95"] else "")

    def rate(d):
        return (
            "n/a"
            if d["rate"] is None
            else f"{100 * d['rate']:.1f} [{100 * d['ci95'][0]:.1f}, {100 * d['ci95'][1]:.1f}]"
        )

    lines = [
        f"sweep {doc['scenario']}: {len(doc['configurations'])} configurations x {doc['runs']} missions "
        f"(seeds {doc['seeds'][0]}..{doc['seeds'][1]})",
        "  configuration | reduction % [95 % CI] | manoeuvre-only % | goal % | crash % | exit",
    ]
    for c in doc["configurations"]:
        st = c["statistics"]
        values = ", ".join(f"{k}={v}" for k, v in c["values"].items())
        lines.append(
            f"  {values} | {ci(st['cost_reduction_percent'])} | {ci(st['manoeuvre_cost_reduction_percent'])}"
            f" | {rate(st['goal_rate'])} | {rate(st['crash_rate'])} | {c['exit_code']}"
        )
    lines.append(f"sweep: {path}")
    return "\n".join(lines)
