"""The Jinja templates beside this package and the helpers they call to print values."""

from __future__ import annotations

import math
from pathlib import Path

import jinja2

from verifier.core.runs import version

from ._values import bounds, num


def reports_dir() -> Path:
    """The folder of the report templates (this package's own folder)."""
    return Path(__file__).resolve().parent


def environment(autoescape: bool) -> jinja2.Environment:
    """The templates' environment: autoescaped for HTML, literal for Markdown; strict about
    undefined names; the helpers below as globals (``num``, ``beta``, ``secs``, ``num1``) and
    the ``cell`` filter."""
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(reports_dir())), undefined=jinja2.StrictUndefined,
                             autoescape=autoescape, keep_trailing_newline=True, trim_blocks=False)
    env.globals.update(num=num_text, beta=beta_text, secs=secs_text, num1=num1_text, generator_version=version())
    env.filters["cell"] = cell
    return env


def num_text(v) -> str:
    """A number with six decimals (six significant digits from 1e6 on), "inf", or "" when missing."""
    if v is None:
        return ""
    v = float(v)
    if math.isinf(v):
        return "inf"
    return f"{v:.6f}" if abs(v) < 1e6 else f"{v:.6g}"


def beta_text(d) -> str:
    """Be(alpha, beta) of a stored Beta distribution, "" when there is none."""
    return f"Be({d['alpha']:g}, {d['beta']:g})" if d else ""


def secs_text(v) -> str:
    """Seconds with four decimals, "" when missing."""
    x = num(v)
    return "" if math.isnan(x) else f"{x:.4f}"


def num1_text(v) -> str:
    """A number with one decimal, "inf", or "" when missing."""
    x = num(v)
    return "" if math.isnan(x) else "inf" if math.isinf(x) else f"{x:.1f}"


def cell(v) -> str:
    """A value inside a Markdown table cell: no pipes or line breaks that would split the table."""
    return str(v).replace("|", "\\|").replace("\r", " ").replace("\n", " ")


def bounds_text(b) -> str:
    """A stored bounds object as "value [lower, upper]" (the value alone when the bounds are exact
    or missing), "" when it has no value."""
    v, lo, hi = bounds(b)
    if math.isnan(v):
        return ""
    if lo == hi == v or math.isnan(lo) or math.isnan(hi):
        return num_text(v)
    return f"{num_text(v)} [{num_text(lo)}, {num_text(hi)}]"


def state_text(state) -> str:
    """A state as "var=value var=value"."""
    if not isinstance(state, dict):
        return ""
    return " ".join(f"{k}={v}" for k, v in state.items())


def plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")
