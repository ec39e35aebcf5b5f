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


def render_markdown(report: dict) -> str:
    """The Markdown safety report of a verify report (the dict stored as report.json)."""
    return environment(False).get_template("safety_report.md.j2").render(r=report)


def write_verify_report(report: dict, out_dir: StrPath) -> tuple[Path, Path]:
    """Write ``report.json`` (strict JSON: inf/nan as strings) and ``report.md`` into ``out_dir``,
    each atomically and never through a symbolic link."""
    out_dir = Path(out_dir)
    js = write_text(out_dir / "report.json", json.dumps(json_safe(report), indent=2) + "\n")
    md = write_text(out_dir / "report.md", render_markdown(report))
    return js, md
