"""The safety report: ``report.json`` (schema ``twinguard.safety-report/1``) and ``report.md``."""

from __future__ import annotations

import json
import math
from datetime import datetime, timezone
from pathlib import Path

import jinja2

SCHEMA = "twinguard.safety-report/1"


def reports_dir() -> Path:
    return Path(__file__).resolve().parent.parent / "reports"


def safety_clause(verdict: str, safety: dict, threshold: float, what: str = "min-cost scheduler") -> str:
    rel = {"holds": ">=", "violated": "<", "inconclusive": "straddles"}[verdict]
    return (f"{what} P[!crash U goal] in [{safety['lower']:.6f}, {safety['upper']:.6f}] {rel} "
            f"threshold {threshold:g}")


def _num(v) -> str:
    if v is None:
        return ""
    v = float(v)
    if math.isinf(v):
        return "inf"
    return f"{v:.6f}" if abs(v) < 1e6 else f"{v:.6g}"


def _beta(d) -> str:
    return f"Be({d['alpha']:g}, {d['beta']:g})" if d else ""


def _json_safe(obj):
    if isinstance(obj, float) and (math.isinf(obj) or math.isnan(obj)):
        return str(obj)
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    return obj


def now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def render_markdown(report: dict) -> str:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(reports_dir())), undefined=jinja2.StrictUndefined,
                             autoescape=False, keep_trailing_newline=True)
    env.globals.update(num=_num, beta=_beta)
    return env.get_template("safety_report.md.j2").render(r=report)


def write(report: dict, out_dir: Path) -> tuple[Path, Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    js = out_dir / "report.json"
    md = out_dir / "report.md"
    js.write_text(json.dumps(_json_safe(report), indent=2) + "\n", encoding="utf-8")
    md.write_text(render_markdown(report), encoding="utf-8")
    return js, md
