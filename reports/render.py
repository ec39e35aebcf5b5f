"""Re-rendering a stored run: :func:`render_run` finds what kind of run a folder holds and writes
its figures, report.html and report.md from the run's own files only."""

from __future__ import annotations

from pathlib import Path

from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.missionlog import is_mission_log

from .campaign_html import render_campaign
from .mission_html import render_mission
from .sweep_html import render_sweep
from .verify_html import render_verify

_WHICH_FOLDER = (
    "pass the --out folder of `twinguard verify`, `twinguard campaign` or `twinguard sweep`, "
    "or the folder of the `twinguard monitor --log` file"
)


def render_run(run_dir: Path, *, html: bool = True, md: bool = True) -> list[Path]:
    """Draw the figures of the run in ``run_dir`` into ``run_dir/figures/`` and write
    ``report.html`` (``html``) and ``report.md`` (``md``); returns the paths written.  The run kind
    follows from the files present: ``report.json`` (verify), ``sweep.json`` (sweep),
    ``campaign.json`` (campaign) or ``mission.jsonl`` (monitor).
    ``run_dir`` may also name the report.json or the mission log itself."""
    run_dir = Path(run_dir)
    log = None
    if run_dir.is_file():
        if run_dir.name == "report.json":
            run_dir = run_dir.parent
        elif run_dir.suffix == ".jsonl":
            run_dir, log = run_dir.parent, run_dir
        else:
            raise UsageError(
                f"{run_dir} is a file, not a run folder", hint="pass the folder holding report.json or mission.jsonl"
            )
    if not run_dir.is_dir():
        raise UsageError(f"run folder {run_dir} does not exist", hint=_WHICH_FOLDER)
    if log is None and (run_dir / "report.json").is_file():
        return render_verify(run_dir, html=html, md=md)
    if log is None and (run_dir / "sweep.json").is_file():
        return render_sweep(run_dir, html=html, md=md)
    if log is None and (run_dir / "campaign.json").is_file():
        return render_campaign(run_dir, html=html, md=md)
    log = log or _find_log(run_dir)
    if log is None:
        raise UsageError(
            f"{run_dir} has neither report.json nor mission.jsonl, so it is not a twinguard run", hint=_WHICH_FOLDER
        )
    return render_mission(run_dir, log, html=html, md=md)


def _find_log(run_dir: Path) -> Path | None:
    """mission.jsonl, else the one *.jsonl of the folder that starts with a mission-log header."""
    if (run_dir / "mission.jsonl").is_file():
        return run_dir / "mission.jsonl"
    logs = [p for p in sorted(run_dir.glob("*.jsonl")) if is_mission_log(p)]
    if len(logs) > 1:
        raise UsageError(
            f"{run_dir} holds {len(logs)} mission logs ({', '.join(p.name for p in logs)})",
            hint="pass the log itself, or keep one mission per folder",
        )
    return logs[0] if logs else None
