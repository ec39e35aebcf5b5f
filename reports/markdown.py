"""The safety report of ``twinguard verify``: ``report.json`` (schema ``twinguard.safety-report/1``)
and its Markdown rendering ``report.md`` (template ``safety_report.md.j2``)."""

from __future__ import annotations

import json
from pathlib import Path

from verifier.core.runs import json_safe

from ._templates import environment


def render_markdown(report: dict) -> str:
    """The Markdown safety report of a verify report (the dict stored as report.json)."""
    return environment(False).get_template("safety_report.md.j2").render(r=report)


def write_verify_report(report: dict, out_dir) -> tuple[Path, Path]:
    """Write ``report.json`` (strict JSON: inf/nan as strings) and ``report.md`` into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    js = out_dir / "report.json"
    md = out_dir / "report.md"
    js.write_text(json.dumps(json_safe(report), indent=2) + "\n", encoding="utf-8")
    md.write_text(render_markdown(report), encoding="utf-8")
    return js, md
