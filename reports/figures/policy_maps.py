"""Policy maps (``twinguard.policy-map/1``): the chosen action in every decision state, as small
multiples over damage levels -- UAV delivery on the grid, collision avoidance over own band and
time to encounter. What an action does comes from the run's action table, not from its name."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from twinguard.verifier.core import contract

from .._values import action_table, direction_of, manoeuvre_of
from ._style import dedupe, figure, grid_axes, label, legend_handles, manoeuvre_colours, save, styled

_UAV_KEYS = ("x", "y", "k", "z1", "z2")
_ENCOUNTER_KEYS = ("own", "t", "intruder", "z1", "z2")


@styled
def has_map_drawing(scenario: dict | None) -> bool:
    """Does the scenario kind have a policy map drawing (the UAV's grid, the encounter's bands)?"""
    return scenario is not None and scenario.get("model") in (contract.UAV, contract.COLLISION)


def policy_map(doc: dict, scenario: dict | None, path, *, title: str | None = None) -> Path | None:
    """The policy map of a run as small multiples; None when the scenario kind has no map drawing
    (a plain PRISM model) or the map lacks the kind's variables."""
    if not scenario or not isinstance(doc, dict):
        return None
    kind = scenario.get("model")
    variables = set(doc.get("variables") or [])
    if kind == contract.UAV and set(_UAV_KEYS) <= variables:
        return _uav_map(doc, scenario, path, title)
    if kind == contract.COLLISION and set(_ENCOUNTER_KEYS) <= variables:
        return _encounter_map(doc, scenario, path, title)
    return None


def _decisions(doc: dict, keys: tuple[str, ...]) -> dict[tuple, str]:
    """(values of ``keys``) -> action of every decision state (none with a pending sub-step)."""
    variables = list(doc["variables"])
    idx = [variables.index(k) for k in keys]
    pend = variables.index(contract.PENDING) if contract.PENDING in variables else None
    out = {}
    for row in doc.get("states") or ():
        if pend is not None and row[pend] != 0:
            continue
        out[tuple(int(row[i]) for i in idx)] = str(row[-1])
    return out


def _damage_slices(z1: int, z2: int, fail: int) -> list[tuple[int, int]]:
    top = max(fail - 1, 0)
    return dedupe([(z1, z2), (min(z1 + 2, top), min(z2 + 2, top)), (top, top), (top, z2)])[:4]


def _finish(fig, handles, path, title) -> Path:
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 4), frameon=False)
    if title:
        fig.suptitle(label(title, 80))
    return save(fig, path)


# --------------------------------------------------------------------------------------------
# UAV delivery


def _uav_map(doc, scenario, path, title):
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    ctx = scenario.get("context") or {}
    W, H = int(ctx["width"]), int(ctx["height"])
    colours = manoeuvre_colours(scenario.get("manoeuvres") or [])
    actions = action_table(scenario)
    fail = int((scenario.get("damage") or {}).get("failure_level", 1))
    init = doc.get("initial") or {}
    z1, z2 = int(init.get("z1", 0)), int(init.get("z2", 0))
    dec = _decisions(doc, _UAV_KEYS)
    slices = _damage_slices(z1, z2, fail)
    n = len(slices)
    ncols = 2 if n == 4 else n
    nrows = math.ceil(n / ncols)
    cell = 3.0 / max(W, H)  # inches per grid cell
    fig = figure(((cell * W + 0.55) * ncols + 0.2, (cell * H + 0.65) * nrows + 0.75), layout="compressed")
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False).ravel())
    for ax, level in zip(axes, slices):
        _uav_panel(ax, ctx, init, level, dec, actions, colours)
    for ax in axes[n:]:
        ax.set_visible(False)
    used = {manoeuvre_of(v, actions) for v in dec.values()}
    handles = legend_handles({m: c for m, c in colours.items() if m in used})
    handles += [
        Patch(facecolor="0.3", edgecolor="0.65", hatch="xx", label="no-fly"),
        Line2D([], [], ls="none", marker="o", mfc="gold", mec="black", ms=8, label="next target"),
        Line2D([], [], ls="none", marker="s", mfc="none", mec="tab:green", ms=8, label="start"),
        Patch(facecolor="#ffe9a8", edgecolor="black", label="UAV position"),
    ]
    return _finish(fig, handles, path, title)


def _uav_panel(ax, ctx, init, level, dec, actions, colours) -> None:
    """One damage level (z1, z2) of the grid: no-fly cells, the arrows of the chosen moves, the
    targets in delivery order, the start and the UAV's cell."""
    from matplotlib.patches import Rectangle

    W, H = int(ctx["width"]), int(ctx["height"])
    start = tuple(ctx.get("start") or (0, 0))
    k0 = int(init.get("k", 0))
    pos = (int(init.get("x", start[0])), int(init.get("y", start[1])))
    a, b = level
    grid_axes(ax, W, H)
    for cx, cy in sorted({tuple(c) for c in ctx.get("no_fly") or ()}):
        ax.add_patch(Rectangle((cx - 0.5, cy - 0.5), 1, 1, facecolor="0.3", edgecolor="0.65", hatch="xx", lw=0.0))
    arrows: dict[str, list] = {}
    for x in range(W):
        for y in range(H):
            act = dec.get((x, y, k0, a, b))
            d = direction_of(act, actions) if act is not None else None
            if d is not None:
                arrows.setdefault(manoeuvre_of(act, actions), []).append((x, y, *contract.DIRECTIONS[d]))
    for m in sorted(arrows, key=lambda m: list(colours).index(m) if m in colours else len(colours)):
        xs, ys, us, vs = (np.array(v, dtype=float) for v in zip(*arrows[m]))
        ax.quiver(
            xs,
            ys,
            us * 0.62,
            vs * 0.62,
            color=colours.get(m, "0.5"),
            pivot="mid",
            angles="xy",
            scale_units="xy",
            scale=1,
            width=0.012,
            headwidth=3.6,
            headlength=3.4,
            headaxislength=3.0,
        )
    for i, (tx, ty) in enumerate(tuple(t) for t in ctx.get("targets") or ()):
        done, nxt = i < k0, i == k0
        ax.plot(
            tx,
            ty,
            "o",
            ms=11,
            mfc="0.85" if done else "gold" if nxt else "white",
            mec="0.5" if done else "black",
            mew=1.4 if nxt else 0.8,
            zorder=4,
        )
        ax.text(
            tx,
            ty,
            str(i + 1),
            ha="center",
            va="center",
            fontsize=7,
            zorder=5,
            color="0.45" if done else "black",
            parse_math=False,
        )
    ax.plot(*start, "s", ms=11, mfc="none", mec="tab:green", mew=1.4, zorder=4)
    ax.add_patch(
        Rectangle((pos[0] - 0.5, pos[1] - 0.5), 1, 1, facecolor="#ffe9a8", edgecolor="black", lw=1.2, zorder=0.8)
    )
    tag = " (now)" if (a, b) == (int(init.get("z1", 0)), int(init.get("z2", 0))) else ""
    ax.set_title(f"k = {k0}, z1 = {a}, z2 = {b}{tag}", parse_math=False)


# --------------------------------------------------------------------------------------------
# collision avoidance


def _encounter_map(doc, scenario, path, title):
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D

    ctx = scenario.get("context") or {}
    B, T = int(ctx["bands"]), int(ctx["horizon"])
    colours = manoeuvre_colours(scenario.get("manoeuvres") or [])
    names = list(colours)
    fail = int((scenario.get("damage") or {}).get("failure_level", 1))
    init = doc.get("initial") or {}
    z1, z2 = int(init.get("z1", 0)), int(init.get("z2", 0))
    intr0 = int(init.get("intruder", ctx.get("intruder_initial", 0)))
    now = (intr0, z1, z2, int(init.get("own", ctx.get("own_initial", 0))), int(init.get("t", T)))
    panel = {
        "dec": _decisions(doc, _ENCOUNTER_KEYS),
        "actions": action_table(scenario),
        "names": names,
        "cmap": ListedColormap([colours[n] for n in names] or ["0.5"]),
        "B": B,
        "T": T,
        "now": now,
    }
    bands = dedupe([intr0] + [int(round(v)) for v in np.linspace(0, B - 1, min(B, 3))])[:4]
    bands.sort()
    top = max(fail - 1, 0)
    levels = dedupe([(z1, z2), (min(z1 + 2, top), min(z2 + 2, top))])
    fig = figure((2.6 * len(bands) + 0.6, 2.5 * len(levels) + 0.8))
    axes = fig.subplots(len(levels), len(bands), squeeze=False)
    for r, level in enumerate(levels):
        for c, j in enumerate(bands):
            _encounter_panel(axes[r][c], j, level, panel)
            if r == len(levels) - 1:
                axes[r][c].set_xlabel("time to encounter t")
            if c == 0:
                axes[r][c].set_ylabel("own band")
    handles = legend_handles(colours)
    handles += [
        Line2D([], [], color="crimson", ls="--", label="intruder band"),
        Line2D([], [], ls="none", marker="o", mfc="none", mec="black", mew=1.8, ms=9, label="current state"),
    ]
    return _finish(fig, handles, path, title)


def _encounter_panel(ax, j: int, level: tuple[int, int], p: dict) -> None:
    """Intruder band ``j`` at damage level (z1, z2): the manoeuvre in every (own band, t) cell as
    its colour, and an arrow for the band change it flies (the table's ``move``)."""
    B, T, names = p["B"], p["T"], p["names"]
    a, b = level
    grid = np.full((B, T), np.nan)
    us, vs, xs, ys = [], [], [], []
    for own in range(B):
        for t in range(1, T + 1):
            effect = p["actions"].get(p["dec"].get((own, t, j, a, b)))
            if not isinstance(effect, dict) or effect.get("manoeuvre") not in names:
                continue
            grid[own, t - 1] = names.index(effect["manoeuvre"])
            mv = int(effect.get("move") or 0)
            norm = math.hypot(1, mv)
            xs.append(t)
            ys.append(own)
            us.append(-0.62 / norm)  # time to encounter decreases along the flight
            vs.append(0.62 * mv / norm)
    ax.pcolormesh(
        np.arange(0.5, T + 1),
        np.arange(-0.5, B),
        np.ma.masked_invalid(grid),
        cmap=p["cmap"],
        vmin=-0.5,
        vmax=max(len(names), 1) - 0.5,
        edgecolors="white",
        linewidth=0.5,
    )
    if xs:
        ax.quiver(
            xs,
            ys,
            us,
            vs,
            color="black",
            pivot="mid",
            angles="xy",
            scale_units="xy",
            scale=1,
            width=0.01,
            headwidth=3.5,
            alpha=0.75,
        )
    ax.axhspan(j - 0.5, j + 0.5, fill=False, ec="crimson", lw=1.4, ls="--")
    intr0, z1, z2, own0, t0 = p["now"]
    if (j, a, b) == (intr0, z1, z2):
        ax.plot(t0, own0, "o", ms=12, mfc="none", mec="black", mew=1.8)
    ax.set_xlim(T + 0.5, 0.5)
    ax.set_ylim(-0.5, B - 0.5)
    ax.set_xticks(range(T, 0, -max(1, T // 5)))
    ax.set_yticks(range(B))
    ax.set_title(f"intruder band {j}, z = ({a}, {b})", parse_math=False)
