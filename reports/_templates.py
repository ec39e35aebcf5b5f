"""The Jinja templates beside this package and the helpers they call to print values."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import jinja2

from twinguard.verifier.core.runs import cache_dir, version

from ._values import bounds, num


def reports_dir() -> Path:
    """The folder of the report templates (this package's own folder)."""
    return Path(__file__).resolve().parent


def environment(autoescape: bool) -> jinja2.Environment:
    """The templates' environment: autoescaped for HTML, literal for Markdown; strict about
    undefined names; the helpers below as globals (``num``, ``count``, ``setting``, ``beta``,
    ``secs``, ``num1``) and
    the filters ``cell``, ``md`` (a run's value as Markdown text), ``code`` (as a code span) and
    ``valuation`` (a state, ``(s=1, t=0)``)."""
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(reports_dir())),
        undefined=jinja2.StrictUndefined,
        autoescape=autoescape,
        keep_trailing_newline=True,
        trim_blocks=False,
        bytecode_cache=bytecode_cache(),
    )
    env.globals.update(
        num=num_text,
        count=count_text,
        setting=setting_text,
        beta=beta_text,
        secs=secs_text,
        num1=num1_text,
        generator_version=version(),
    )
    env.filters["cell"] = cell
    env.filters["md"] = md_text
    env.filters["code"] = md_code
    env.filters["valuation"] = valuation_text
    return env


def bytecode_cache() -> jinja2.BytecodeCache | None:
    """Jinja's cache of compiled templates, in twinguard's cache folder (twinguard.verifier.core.runs.cache_dir:
    $TWINGUARD_CACHE, or ~/.cache/twinguard): compiling the report template takes 90 ms of a one-shot
    verify, loading it back 2 ms. Keyed by each template's source, so an edited template is compiled
    again; None (no cache, the same output) where the folder cannot be written."""
    folder = cache_dir() / "jinja"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return jinja2.FileSystemBytecodeCache(str(folder)) if os.access(folder, os.W_OK) else None


def valuation_text(state: dict) -> str:
    """A state's variable values as ``(s=1, t=0)`` (booleans as true/false)."""
    return "(" + ", ".join(f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in state.items()) + ")"


def num_text(v) -> str:
    """A number with six decimals (six significant digits from 1e6 on), "inf", or "" when missing."""
    if v is None:
        return ""
    v = float(v)
    if math.isinf(v):
        return "inf"
    return f"{v:.6f}" if abs(v) < 1e6 else f"{v:.6g}"


def count_text(v) -> str:
    """A count (of trials): a whole number as one (``38``, not ``38.000000``), an expected count of
    a sensed mission with two decimals, "" when missing."""
    x = num(v)
    if math.isnan(x):
        return ""
    return "inf" if math.isinf(x) else f"{x:.0f}" if x == round(x) else f"{x:.2f}"


def setting_text(v) -> str:
    """A run setting as a reader writes it: yes/no for a flag, "none" for a setting left unset,
    ``a=1, b=2`` for a mapping and ``1, 2`` for a list (not Python's ``True`` or raw JSON)."""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if v is None:
        return "none"
    if isinstance(v, dict):
        return ", ".join(f"{k}={setting_text(x)}" for k, x in v.items()) or "none"
    if isinstance(v, (list, tuple)):
        return ", ".join(setting_text(x) for x in v) or "none"
    return str(v)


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


# Markdown (CommonMark / GitHub) punctuation that could start a link, an image, emphasis, code,
# a heading, a table cell or strike-through, escaped with a backslash; ``&<>`` become entities.
_MD_PUNCT = frozenset("\\`*_[]()#!|~")
_MD_ENTITIES = {"&": "&amp;", "<": "&lt;", ">": "&gt;"}
_CODE_UNSAFE = re.compile(r"[`<>&|\r\n]")


def md_text(v) -> str:
    """A value from a run as literal Markdown text: ``&``, ``<``, ``>`` as entities (no raw HTML),
    a backslash before every character of ``\\ ` * _ [ ] ( ) # ! | ~`` (no link, image, emphasis,
    code span, heading or table cell comes from the value), line breaks as spaces."""
    out = []
    for ch in str(v).replace("\r\n", " ").replace("\r", " ").replace("\n", " "):
        if ch in _MD_ENTITIES:
            out.append(_MD_ENTITIES[ch])
        elif ch in _MD_PUNCT:
            out.append("\\" + ch)
        else:
            out.append(ch)
    return "".join(out)


def md_code(v) -> str:
    """A value from a run as an inline code span -- when a code span shows it literally and safely
    (no backtick, ``<``, ``>``, ``&``, pipe or line break: a code span shows everything else as it
    is) -- otherwise as escaped text (:func:`md_text`)."""
    s = str(v)
    if s and not _CODE_UNSAFE.search(s) and s.strip(" ") == s:
        return f"`{s}`"
    return md_text(s)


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
