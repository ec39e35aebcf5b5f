"""Figures of a monitored mission, one point per step of the log: the cost (expected to go and
actual), the safety of the flown policy, and the action taken."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from twinguard.verifier.core import contract

from .._values import action_table, bounds, direction_of, manoeuvre_of, num
from ._style import dedupe, figure, label, legend_handles, manoeuvre_colours, save, styled


def _planned(steps):
    return [s for s in steps if isinstance(s.get("plan"), dict)]


def _mark_alerts(ax, steps) -> None:
    for ta in (s["t"] for s in steps if s.get("alert")):
        ax.axvline(ta, color="crimson", alpha=0.25, lw=2.5)


@styled
def mission_cost(steps: list[dict], path, *, initial_expected: float | None = None) -> Path | None:
    """Expected cost-to-go of the flown policy (with its sound bounds) and the actual cumulative cost
    per step, as in the paper's mission-cost figure."""
    planned = _planned(steps)
    if not steps:
        return None
    fig = figure((6.8, 3.9))
    ax = fig.add_subplot()
    t_all = np.array([s["t"] for s in steps], dtype=float)
    cum = np.array([num(s.get("cumulative_cost")) for s in steps])
    ax.step(t_all, cum, where="post", color="black", lw=1.6, label="actual cumulative cost")
    if planned:
        t = np.array([s["t"] for s in planned], dtype=float)
        v, lo, hi = (np.array(c) for c in zip(*(bounds(s["plan"].get("expected_cost_to_go")) for s in planned)))
        ok = np.isfinite(v)
        ax.plot(
            t[ok], v[ok], "-", color="tab:blue", lw=1.6, marker="o", ms=2.5, label="expected cost-to-go (flown policy)"
        )
        both = ok & np.isfinite(lo) & np.isfinite(hi)
        if both.any():
            ax.fill_between(t[both], lo[both], hi[both], color="tab:blue", alpha=0.2, lw=0, label="sound bounds")
        spent = {s["t"]: num(s.get("cumulative_cost")) for s in steps}
        tot = np.array([spent[tt] for tt in t]) + v
        ax.plot(t[ok], tot[ok], ":", color="tab:blue", lw=1.2, label="cumulative + expected to go")
    init = num(initial_expected)
    if math.isfinite(init):
        ax.axhline(init, color="0.5", ls="--", lw=1.0, label=f"initial expected cost {init:.1f}")
    _mark_alerts(ax, steps)
    ax.set_xlabel("time step")
    ax.set_ylabel("cost")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    fig.legend(loc="outside lower center", ncols=2, frameon=False)
    return save(fig, path)


@styled
def mission_safety(steps: list[dict], path, *, threshold: float | None = None) -> Path | None:
    """P[!crash U goal] of the flown policy per planned step with its sound bounds, the best
    achievable safety and the threshold; alert steps shaded."""
    planned = _planned(steps)
    if not planned:
        return None
    fig = figure((6.8, 3.6))
    ax = fig.add_subplot()
    t = np.array([s["t"] for s in planned], dtype=float)
    v, lo, hi = (np.array(c) for c in zip(*(bounds(s["plan"].get("safety")) for s in planned)))
    mx = np.array([bounds(s["plan"].get("max_safety"))[0] for s in planned])
    ax.plot(t, mx, "--", color="tab:green", lw=1.2, label="best achievable (max-safety)")
    ax.plot(t, v, "-o", color="tab:blue", ms=2.5, lw=1.5, label="flown policy")
    both = np.isfinite(lo) & np.isfinite(hi)
    if both.any():
        ax.fill_between(t[both], lo[both], hi[both], color="tab:blue", alpha=0.25, lw=0, label="sound bounds")
    thr = num(threshold)
    if math.isfinite(thr):
        ax.axhline(thr, color="crimson", ls="--", lw=1.2, label=f"threshold {thr:g}")
    _mark_alerts(ax, steps)
    finite = [x for x in np.concatenate([v, lo, mx, [thr]]) if math.isfinite(x)]
    ax.set_ylim(max(0.0, min(finite) - 0.02) if finite else 0.0, 1.005)
    ax.set_xlabel("time step")
    ax.set_ylabel("P[!crash U goal]")
    ax.grid(alpha=0.3)
    fig.legend(loc="outside lower center", ncols=2, frameon=False)
    return save(fig, path)


@styled
def mission_actions(steps: list[dict], scenario: dict | None, path) -> Path | None:
    """The action taken at every step: direction (or manoeuvre) on the y axis, coloured by
    manoeuvre; other markers, outlined, where another policy than the min-cost one was flown."""
    from matplotlib.lines import Line2D

    taken = [
        (s["t"], s["decision"])
        for s in steps
        if isinstance(s.get("decision"), dict) and s["decision"].get("action") is not None
    ]
    if not taken:
        return None
    colours = manoeuvre_colours((scenario or {}).get("manoeuvres") or [])
    actions = action_table(scenario)
    rows = []  # (manoeuvre, row of the plot: the heading, else the manoeuvre)
    for _, d in taken:
        m = manoeuvre_of(d["action"], actions)
        rows.append((m, direction_of(d["action"], actions) or m))
    cats = [c for c in contract.DIRECTIONS if any(r[1] == c for r in rows)]
    extra = dedupe(r[1] for r in rows if r[1] not in contract.DIRECTIONS)
    order = list(colours)
    cats += sorted(extra, key=lambda c: order.index(c) if c in order else len(order))
    fig = figure((6.8, 1.2 + 0.35 * len(cats)))
    ax = fig.add_subplot()
    policies = dedupe(str(d.get("policy")) for _, d in taken)
    shapes = {p: m for p, m in zip(policies, ("o", "s", "^", "D", "v"))}
    fallback = iter(("0.3", "0.5", "0.7", "0.1"))
    for (t, d), (m, cat) in zip(taken, rows):
        if m not in colours:
            colours[m] = next(fallback, "0.5")
        ax.plot(
            t,
            cats.index(cat),
            shapes.get(str(d.get("policy")), "o"),
            color=colours[m],
            ms=6,
            mec="black" if d.get("policy") not in (None, "min_cost") else colours[m],
            mew=0.6,
        )
    ax.set_yticks(range(len(cats)), [label(c, 16) for c in cats])
    ax.set_ylim(len(cats) - 0.4, -0.6)
    ax.set_xlabel("time step")
    ax.grid(axis="x", alpha=0.3)
    handles = legend_handles({m: colours[m] for m in dedupe(m for m, _ in rows)})
    if len(policies) > 1 or policies != ["min_cost"]:
        handles += [
            Line2D([], [], ls="none", marker=shapes[p], mfc="white", mec="black", label=f"policy {label(p, 16)}")
            for p in policies
        ]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    return save(fig, path)
