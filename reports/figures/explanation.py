"""The critical states of an explanation (``twinguard.explanation/1``) on the UAV's grid: where the
crash probability comes from, summed by grid cell and by the two panels' damage levels."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twinguard.verifier.core import contract

from ._style import figure, grid_axes, label, save, styled

_KEYS = ("x", "y", "z1", "z2")


def _sums(table: dict, W: int, H: int, levels: int) -> tuple[np.ndarray, np.ndarray]:
    """(mass by cell [y, x], mass by damage [z2, z1]) of the stored rows."""
    variables = list(table["variables"])
    ix, iy, i1, i2 = (variables.index(k) for k in _KEYS)
    cells, damage = np.zeros((H, W)), np.zeros((levels, levels))
    for row in table.get("rows") or ():
        m = float(row[-1])
        x, y, z1, z2 = int(row[ix]), int(row[iy]), int(row[i1]), int(row[i2])
        if 0 <= x < W and 0 <= y < H:
            cells[y, x] += m
        if 0 <= z1 < levels and 0 <= z2 < levels:
            damage[z2, z1] += m
    return cells, damage


@styled
def critical_map(table: dict, scenario: dict | None, path, *, title: str | None = None) -> Path | None:
    """Two heat maps of the critical states' crash masses: by grid cell (no-fly cells hatched,
    targets numbered in delivery order, the start a green square) and by damage levels (z1 across,
    z2 up). None for a model other than UAV delivery, or a table without its variables."""
    if not scenario or scenario.get("model") != contract.UAV or not isinstance(table, dict):
        return None
    if not set(_KEYS) <= set(table.get("variables") or ()):
        return None
    from matplotlib.colors import Normalize
    from matplotlib.patches import Rectangle

    ctx = scenario.get("context") or {}
    W, H = int(ctx["width"]), int(ctx["height"])
    levels = int((scenario.get("damage") or {}).get("failure_level", 1)) + 1
    cells, damage = _sums(table, W, H, levels)
    top = max(float(cells.max()), float(damage.max()), 1e-300)
    norm = Normalize(0.0, top)
    fig = figure((8.6, 4.3))
    left, right = fig.subplots(1, 2, width_ratios=[W, max(levels, 1) * W / max(H, 1)])
    shown = np.ma.masked_equal(cells, 0.0)
    im = left.imshow(shown, origin="lower", cmap="Reds", norm=norm, interpolation="nearest", zorder=0.5)
    grid_axes(left, W, H)
    for cx, cy in sorted({tuple(c) for c in ctx.get("no_fly") or ()}):
        left.add_patch(Rectangle((cx - 0.5, cy - 0.5), 1, 1, facecolor="0.3", edgecolor="0.65", hatch="xx", lw=0.0))
    for i, (tx, ty) in enumerate(tuple(t) for t in ctx.get("targets") or ()):
        left.plot(tx, ty, "o", ms=10, mfc="white", mec="black", mew=0.8, zorder=4)
        left.text(tx, ty, str(i + 1), ha="center", va="center", fontsize=7, zorder=5, parse_math=False)
    start = tuple(ctx.get("start") or (0, 0))
    left.plot(*start, "s", ms=10, mfc="none", mec="tab:green", mew=1.4, zorder=4)
    left.set_title("by grid cell", fontsize=10)
    left.set_xlabel("x")
    left.set_ylabel("y")
    right.imshow(np.ma.masked_equal(damage, 0.0), origin="lower", cmap="Reds", norm=norm, interpolation="nearest")
    right.set_xticks(range(levels))
    right.set_yticks(range(levels))
    right.set_xticks(np.arange(-0.5, levels, 1), minor=True)
    right.set_yticks(np.arange(-0.5, levels, 1), minor=True)
    right.grid(which="minor", color="0.88", lw=0.5)
    right.tick_params(which="minor", length=0)
    right.set_xlabel("z1 (panel 1 damage level)")
    right.set_ylabel("z2 (panel 2 damage level)")
    right.set_title("by damage levels", fontsize=10)
    fig.colorbar(im, ax=[left, right], label="crash mass (expected visits x one-step crash probability)", shrink=0.8)
    if title:
        fig.suptitle(label(title, 90), fontsize=10)
    return save(fig, path)
