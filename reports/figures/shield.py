"""Figures of a shielded mission (``monitor --pilot``), from the steps' ``shield`` records: the
budget over time against the certified floor and the threshold, and the proposals the shield
blocked on the UAV's grid."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from twinguard.verifier.core import contract
from twinguard.verifier.core.files import StrPath

from .._values import action_table, direction_of, num
from ._style import figure, grid_axes, label, save, styled


def _shielded(steps: list[dict]) -> list[dict]:
    return [s for s in steps if isinstance(s.get("shield"), dict)]


@styled
def shield_budget(steps: list[dict], path: StrPath, *, threshold: float | None = None) -> Path | None:
    """The budget carried into every step (the mission's guarantee from there), the certified lower
    bound L(s) of the best safety at the state and Q_L of the flown action; blocked proposals and
    steps where the guarantee fell are marked."""
    shielded = _shielded(steps)
    if not shielded:
        return None
    fig = figure((6.8, 3.7))
    ax = fig.add_subplot()
    t = np.array([s["t"] for s in shielded], dtype=float)
    budget = np.array([num(s["shield"].get("budget")) for s in shielded])
    floor = np.array([num(s["shield"].get("safety_lower")) for s in shielded])
    q = np.array([num(s["shield"].get("q_lower")) for s in shielded])
    ax.step(t, budget, where="post", color="black", lw=1.6, label="budget (the guarantee from here)")
    ok = np.isfinite(floor)
    ax.plot(t[ok], floor[ok], "--", color="tab:green", lw=1.2, label="L(s): best safety, certified lower bound")
    ok = np.isfinite(q)
    ax.plot(t[ok], q[ok], "o", color="tab:blue", ms=3, label="Q_L of the flown action")
    blocked = [s for s in shielded if s["shield"].get("blocked")]
    if blocked:
        ax.plot(
            [s["t"] for s in blocked],
            [num(s["shield"].get("budget")) for s in blocked],
            "x",
            color="crimson",
            ms=7,
            mew=1.6,
            label="proposal blocked",
        )
    for s in shielded:
        if num(s["shield"].get("shortfall")) > 0 or (s["shield"].get("deviation") or {}).get("shortfall", 0) > 0:
            ax.axvline(s["t"], color="crimson", alpha=0.25, lw=2.5)
    thr = num(threshold)
    if math.isfinite(thr):
        ax.axhline(thr, color="crimson", ls=":", lw=1.2, label=f"threshold p = {thr:g} (the budget at t = 0)")
    finite = [x for x in np.concatenate([budget, floor, q, [thr]]) if math.isfinite(x) and x > 0]
    ax.set_ylim(max(0.0, min(finite) - 0.02) if finite else 0.0, 1.005)
    ax.set_xlabel("time step")
    ax.set_ylabel("probability")
    ax.grid(alpha=0.3)
    fig.legend(loc="outside lower center", ncols=2, frameon=False)
    return save(fig, path)


@styled
def shield_map(steps: list[dict], scenario: dict | None, path: StrPath) -> Path | None:
    """The UAV's flown track on the grid with each blocked proposal as a red arrow from the cell
    where it was proposed, towards where it would have flown; None for another model or no block."""
    if not scenario or scenario.get("model") != contract.UAV:
        return None
    blocked = [s for s in _shielded(steps) if s["shield"].get("blocked")]
    track = [s["state"] for s in steps if isinstance(s.get("state"), dict) and {"x", "y"} <= set(s["state"])]
    if not blocked or not track:
        return None
    from matplotlib.patches import Rectangle

    ctx = scenario.get("context") or {}
    W, H = int(ctx["width"]), int(ctx["height"])
    actions = action_table(scenario)
    fig = figure((5.6, 5.6 * H / max(W, 1) + 0.8))
    ax = fig.add_subplot()
    grid_axes(ax, W, H)
    for cx, cy in sorted({tuple(c) for c in ctx.get("no_fly") or ()}):
        ax.add_patch(Rectangle((cx - 0.5, cy - 0.5), 1, 1, facecolor="0.3", edgecolor="0.65", hatch="xx", lw=0.0))
    for i, (tx, ty) in enumerate(tuple(x) for x in ctx.get("targets") or ()):
        ax.plot(tx, ty, "o", ms=11, mfc="white", mec="black", mew=0.8, zorder=4)
        ax.text(tx, ty, str(i + 1), ha="center", va="center", fontsize=7, zorder=5, parse_math=False)
    start = tuple(ctx.get("start") or (0, 0))
    ax.plot(*start, "s", ms=11, mfc="none", mec="tab:green", mew=1.4, zorder=4)
    xs, ys = [int(s["x"]) for s in track], [int(s["y"]) for s in track]
    ax.plot(xs, ys, "-", color="tab:blue", lw=1.4, alpha=0.8, zorder=3, label="flown track")
    counts: dict[tuple[int, int], int] = {}
    for s in blocked:
        x, y = int(s["state"]["x"]), int(s["state"]["y"])
        k = counts.get((x, y), 0)
        counts[(x, y)] = k + 1
        d = direction_of(s["shield"]["proposed"], actions)
        if d is None:
            continue
        dx, dy = contract.DIRECTIONS[d]
        off = 0.12 * k  # several blocks at one cell: side by side
        ax.annotate(
            "",
            xy=(x + 0.42 * dx + off * dy, y + 0.42 * dy + off * dx),
            xytext=(x + off * dy, y + off * dx),
            arrowprops={"arrowstyle": "-|>", "color": "crimson", "lw": 1.4},
            zorder=6,
        )
    ax.plot([], [], color="crimson", marker=">", lw=1.4, label="proposal the shield blocked")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(label(f"{len(blocked)} blocked proposal(s)", 60), fontsize=10)
    fig.legend(loc="outside lower center", ncols=2, frameon=False)
    return save(fig, path)
