"""The safety report of ``twinguard verify``: ``report.json`` (schema ``twinguard.safety-report/1``)
and its Markdown rendering ``report.md`` (template ``safety_report.md.j2``). Every value from the
run is escaped on the page (:func:`md_text`, :func:`md_code`): no raw HTML, no links, images or
emphasis from a file or scenario name."""

from __future__ import annotations

import json
from pathlib import Path

from twinguard.verifier.core.files import StrPath, write_text
from twinguard.verifier.core.runs import json_safe

from ._templates import environment, md_code, md_text

__all__ = ["render_markdown", "write_verify_report", "md_text", "md_code"]


def render_markdown(report: dict, explanations: list[dict] | tuple = ()) -> str:
    """The Markdown safety report of a verify report (the dict stored as report.json), with the
    views of the run's explanation files (:func:`twinguard.reports.explanation.explanation_section`)."""
    return environment(False).get_template("safety_report.md.j2").render(r=report, explanations=list(explanations))


def write_verify_report(report: dict, out_dir: StrPath) -> tuple[Path, Path]:
    """Write ``report.json`` (strict JSON: inf/nan as strings) and ``report.md`` into ``out_dir``,
    each atomically and never through a symbolic link; report.md shows the explanation files the
    folder holds."""
    from .explanation import explanation_section

    out_dir = Path(out_dir)
    js = write_text(out_dir / "report.json", json.dumps(json_safe(report), indent=2) + "\n")
    views, _, _ = explanation_section(out_dir, report.get("scenario"), draw=False)
    md = write_text(out_dir / "report.md", render_markdown(report, views))
    return js, md
