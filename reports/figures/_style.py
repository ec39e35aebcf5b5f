"""What every figure shares: the fixed style, the deterministic writer, run text as figure text,
and the manoeuvre colours."""

from __future__ import annotations

import functools
import io
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.files import write_bytes

if TYPE_CHECKING:
    from matplotlib.typing import RcKeyType

_FORMATS = {".svg": {"Date": None}, ".png": {"Software": None}}
_PALETTES = ("Blues", "Reds", "Greens", "Purples", "Oranges", "Greys")
# matplotlib's default style (whatever a matplotlibrc says) plus a fixed SVG hash salt and text as paths
_RC: dict[RcKeyType, Any] = {"svg.hashsalt": "twinguard-report", "svg.fonttype": "path", "figure.dpi": 100}


def styled(draw):
    """Draw (and save) under the fixed style, so a figure does not depend on the local matplotlibrc."""

    @functools.wraps(draw)
    def wrapper(*args, **kwargs):
        import matplotlib
        import matplotlib.style

        with matplotlib.style.context("default"), matplotlib.rc_context(_RC):
            return draw(*args, **kwargs)

    return wrapper


def figure(figsize, layout: Literal["constrained", "compressed", "tight"] = "constrained"):
    """A new matplotlib ``Figure`` (object API: no pyplot, no global backend)."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout=layout)


def save(fig, path) -> Path:
    """Write ``fig`` to ``path`` deterministically (format from the suffix: .svg or .png), atomically
    and never through a symbolic link; missing folders are created."""
    import matplotlib

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in _FORMATS:
        raise UsageError(
            f"cannot write a figure to {path}: unknown format {suffix or '(none)'}",
            hint=f"use one of {', '.join(sorted(_FORMATS))}",
        )
    buf = io.BytesIO()
    with matplotlib.rc_context(_RC), warnings.catch_warnings():
        # a name from the run may hold characters the font lacks: drawn as boxes, not worth a warning
        warnings.filterwarnings("ignore", message="Glyph .* missing from font", category=UserWarning)
        fig.savefig(buf, format=suffix[1:], metadata=_FORMATS[suffix], dpi=120)
    return write_bytes(path, buf.getvalue())  # atomically, never through a symbolic link


def label(text, limit: int = 48) -> str:
    """Run data as figure text: printable, literal dollars (no mathtext), bounded length."""
    s = "".join(c if c.isprintable() else "?" for c in str(text))
    if len(s) > limit:
        s = s[: limit - 1] + "\u2026"
    return s.replace("$", r"\$")


def manoeuvre_colours(manoeuvres) -> dict[str, str]:
    """One colour per manoeuvre; manoeuvres sharing a damage parameter share a hue (gentle blues,
    aggressive reds in the bundled scenarios)."""
    from matplotlib import colormaps
    from matplotlib.colors import to_hex

    groups: dict[str, list[str]] = {}
    for m in manoeuvres or ():
        groups.setdefault(str(m.get("parameter")), []).append(str(m.get("name")))
    out = {}
    for g, (_, names) in enumerate(groups.items()):
        cmap = colormaps[_PALETTES[min(g, len(_PALETTES) - 1)]]
        shades = [0.7] if len(names) == 1 else np.linspace(0.4, 0.95, len(names))
        for name, s in zip(names, shades):
            out[name] = to_hex(cmap(float(s)))
    return out


def legend_handles(colours: dict[str, str]):
    """Legend patches of the manoeuvre colours."""
    from matplotlib.patches import Patch

    return [Patch(facecolor=c, edgecolor="none", label=label(n)) for n, c in colours.items()]


def dedupe(items) -> list:
    """The items in first-seen order, each once."""
    seen, out = set(), []
    for it in items:
        if it not in seen:
            seen.add(it)
            out.append(it)
    return out


def grid_axes(ax, W: int, H: int) -> None:
    """A W x H grid of unit cells centred on the integers, with light lines between cells."""
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(-0.5, H - 0.5)
    ax.set_aspect("equal")
    step = 1 if max(W, H) <= 12 else 2 if max(W, H) <= 24 else 5
    ax.set_xticks(range(0, W, step))
    ax.set_yticks(range(0, H, step))
    ax.set_xticks(np.arange(-0.5, W, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, H, 1), minor=True)
    ax.grid(which="minor", color="0.88", lw=0.5)
    ax.tick_params(which="minor", length=0)
