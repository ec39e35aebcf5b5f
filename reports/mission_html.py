"""The page of a ``twinguard monitor`` run: report.html and report.md from the mission log (and
the policy maps, sensors.json, prediction.json beside it), with the mission figures. What the
templates show is built in :mod:`._mission_view`, the figures are drawn in :mod:`._mission_figures`."""

from __future__ import annotations

from pathlib import Path

from twinguard.verifier.core import schemas
from twinguard.verifier.core.missionlog import read_log, strip_internal

from ._common import figure_files, files, write
from ._mission_figures import mission_figures
from ._mission_view import mission_view, policy_tables
from ._templates import environment
from .explanation import explanation_files, explanation_section


def render_mission(run_dir: Path, log: Path, *, html: bool, md: bool) -> list[Path]:
    """Write report.html and report.md (with the figures) of the mission logged in ``log``."""
    header, steps, summary, notes = read_mission_log(log)
    figs, fig_notes = mission_figures(run_dir, header, steps, summary) if (html or md) else ([], [])
    explanations, explained, ex_notes = explanation_section(run_dir, header.get("scenario_context"), draw=html or md)
    notes = notes + fig_notes + ex_notes
    m = mission_view(log, header, steps, summary)
    m["policy_tables"] = policy_tables(run_dir, header.get("scenario_context"))
    prism = f"{m['name']}.prism" if m["name"] else None
    listed = files(
        run_dir,
        [
            (log.name, f"the mission log ({header.get('schema') or schemas.MISSION_LOG})"),
            ("report.md", "the report as Markdown"),
            (prism, "the PRISM model"),
            (f"{m['name']}.props", "its properties"),
            ("policy_t0.json", "the policy map at the start, as data"),
            ("policy_final.json", "the policy map at the last planned step, as data"),
            ("prediction.json", "the twin's predicted damage distributions"),
            ("sensors.json", "the strain sensors' confusion matrix and accuracy"),
        ]
        + [
            (p.name, "why the plan of that step: crash paths, critical states, witness")
            for p in explanation_files(run_dir)
        ],
        also=("report.md",) if md else (),
    )
    written = [f["path"] for f in figs + explained]
    if html:
        page = (
            environment(True)
            .get_template("mission.html.j2")
            .render(
                m=m, figures=figs, notes=notes, files=listed + figure_files(figs + explained), explanations=explanations
            )
        )
        written.append(write(run_dir / "report.html", page))
    if md:
        text = (
            environment(False)
            .get_template("mission.md.j2")
            .render(m=m, figures=figs, notes=notes, explanations=explanations)
        )
        written.append(write(run_dir / "report.md", text))
    return written


def read_mission_log(path: Path) -> tuple[dict, list[dict], dict | None, list[str]]:
    """(header, steps, summary or None, notes) of a mission log, read only: a last line cut short by
    a kill is skipped (and noted), never removed from the file."""
    header, steps, summary, notes = read_log(path, repair=False)
    return (
        strip_internal(header),
        [strip_internal(r) for r in steps],
        strip_internal(summary) if summary else None,
        notes,
    )
