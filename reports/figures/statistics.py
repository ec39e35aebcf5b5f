"""Figures of a campaign (many missions of one configuration) and of a sweep (campaigns over a grid
of scenario values): histograms over missions, rates with Wilson intervals, means with t-intervals
against a swept value, and the posterior's convergence over the steps of a mission."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._style import figure, label, save, styled

HEADROOM = 1.45  # a histogram's height over its tallest bar: the legend's row sits above the bars
LEGEND_FRAME = {"frameon": True, "framealpha": 0.85, "edgecolor": "none"}  # lines behind a legend stay behind it


def _clean(xs) -> np.ndarray:
    return np.array([float(x) for x in xs if x is not None and np.isfinite(float(x))], dtype=float)


def _hist(ax, xs, colour: str, title: str, unit: str, integer: bool = False) -> None:
    from matplotlib.ticker import MaxNLocator

    a = _clean(xs)
    ax.set_title(label(title, 60), fontsize=10)
    if not len(a):
        ax.text(0.5, 0.5, "no missions to show", ha="center", va="center", transform=ax.transAxes)
        return
    bins: int | np.ndarray
    if integer:
        bins = np.arange(a.min() - 0.5, a.max() + 1.5, 1.0)
    else:
        bins = min(30, max(5, int(np.sqrt(len(a))) + 2))
    counts, _, _ = ax.hist(a, bins=bins, color=colour, alpha=0.75, edgecolor="white")
    ax.axvline(a.mean(), color="black", lw=1.4, label=f"mean {a.mean():.3g}")
    ax.axvline(float(np.median(a)), color="black", lw=1.2, ls="--", label=f"median {np.median(a):.3g}")
    ax.set_xlabel(label(unit, 60))
    ax.set_ylabel("missions")
    # counts of missions (and of integral quantities) are whole numbers: so are their ticks
    ax.yaxis.set_major_locator(MaxNLocator(integer=True, min_n_ticks=1))
    if integer:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True, min_n_ticks=1))
    # the legend goes into head room above the tallest bar, never over one
    ax.set_ylim(0, HEADROOM * max(1.0, float(np.max(counts))))
    ax.legend(fontsize=8, loc="upper center", ncols=2, **LEGEND_FRAME)


@styled
def reductions_figure(total, manoeuvre):
    """Histograms of the cost reduction per mission: total (failure cost included) and manoeuvre-only."""
    fig = figure((8.6, 3.3))
    a, b = fig.subplots(1, 2)
    _hist(a, total, "tab:blue", "cost reduction, total expected cost", "reduction (%)")
    _hist(b, manoeuvre, "tab:green", "cost reduction, manoeuvre cost only", "reduction (%)")
    return fig


@styled
def reductions(total, manoeuvre, path) -> Path:
    """:func:`reductions_figure` written to ``path``."""
    return save(reductions_figure(total, manoeuvre), path)


@styled
def histograms_figure(panels: list[tuple[str, list, str, bool]]):
    """One histogram per (title, values, x label, integer?) panel."""
    fig = figure((min(4.3 * len(panels), 12.9), 3.2))
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    colours = ("tab:purple", "tab:orange", "tab:red", "tab:cyan")
    for i, (ax, (title, xs, unit, integer)) in enumerate(zip(axes, panels)):
        _hist(ax, xs, colours[i % len(colours)], title, unit, integer)
    return fig


@styled
def histograms(panels: list[tuple[str, list, str, bool]], path) -> Path:
    """:func:`histograms_figure` written to ``path``."""
    return save(histograms_figure(panels), path)


@styled
def rates(rows: list[tuple[str, dict]], path, *, crash_bound: float | None = None) -> Path:
    """:func:`rates_figure` written to ``path``."""
    return save(rates_figure(rows, crash_bound=crash_bound), path)


@styled
def rates_figure(rows: list[tuple[str, dict]], *, crash_bound: float | None = None):
    """Rates (goal, crash, ...) with their Wilson intervals; ``crash_bound``: 1 - p, the crash rate
    the safety threshold p allows a policy certified at p (its legend above the bars, not on one)."""
    fig = figure((5.6, 3.0))
    ax = fig.add_subplot()
    names = [label(n) for n, _ in rows]
    r = np.array([100 * (d["rate"] or 0.0) for _, d in rows])
    lo = np.array([100 * d["ci95"][0] if d["ci95"] else np.nan for _, d in rows])
    hi = np.array([100 * d["ci95"][1] if d["ci95"] else np.nan for _, d in rows])
    y = np.arange(len(rows))
    ax.barh(y, r, color=["tab:green", "tab:red", "tab:gray", "tab:orange"][: len(rows)], alpha=0.7)
    ax.errorbar(
        r,
        y,
        xerr=[np.maximum(0, np.nan_to_num(r - lo)), np.maximum(0, np.nan_to_num(hi - r))],
        fmt="none",
        ecolor="black",
        capsize=4,
    )
    if crash_bound is not None:
        ax.axvline(100 * crash_bound, color="tab:red", ls="--", lw=1.2, label=f"1 - p = {100 * crash_bound:.3g} %")
        ax.legend(fontsize=8, frameon=False, loc="lower right", bbox_to_anchor=(1.0, 1.0), borderaxespad=0.2)
    ax.set_yticks(y, names)
    ax.set_xlim(0, 100)
    ax.set_xlabel("missions (%), 95 % Wilson interval")
    return fig


@styled
def convergence(series: dict[str, list[list[float]]], truth: dict[str, float | None], path) -> Path:
    """:func:`convergence_figure` written to ``path``."""
    return save(convergence_figure(series, truth), path)


@styled
def convergence_figure(series: dict[str, list[list[float]]], truth: dict[str, float | None]):
    """The posterior mean of each parameter against the step: the mean over missions and the band
    of their 10-90 % quantiles, with the true value."""
    from matplotlib.ticker import MaxNLocator

    fig = figure((4.3 * max(1, len(series)), 3.2))
    axes = np.atleast_1d(fig.subplots(1, max(1, len(series))))
    for ax, (p, runs) in zip(axes, series.items()):
        n = max((len(r) for r in runs), default=0)
        if n == 0:
            continue
        m = np.full((len(runs), n), np.nan)
        for i, r in enumerate(runs):
            m[i, : len(r)] = r
        t = np.arange(n)
        alive = np.sum(np.isfinite(m), axis=0)
        keep = alive > 0
        mean = np.array([np.nanmean(m[:, j]) if keep[j] else np.nan for j in range(n)])
        q10 = np.array([np.nanquantile(m[:, j], 0.1) if keep[j] else np.nan for j in range(n)])
        q90 = np.array([np.nanquantile(m[:, j], 0.9) if keep[j] else np.nan for j in range(n)])
        ax.fill_between(t[keep], q10[keep], q90[keep], color="tab:blue", alpha=0.2, lw=0, label="10-90 % of missions")
        ax.plot(t[keep], mean[keep], color="tab:blue", lw=1.6, label="mean over missions")
        if truth.get(p) is not None:
            ax.axhline(truth[p], color="black", ls="--", lw=1.1, label=f"true {truth[p]:g}")
        ax.set_title(label(f"posterior mean of {p}"), fontsize=10)
        ax.set_xlabel("step t")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True, min_n_ticks=1))  # steps are whole
        ax.legend(fontsize=8, **LEGEND_FRAME)
    return fig


def _x(values) -> tuple[np.ndarray, list[str], bool]:
    """Positions of swept values: numbers on a (log, when they span a factor >= 20) axis, anything else
    categorical."""
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        x = np.array(values, dtype=float)
        log = bool(np.all(x > 0) and x.max() / x.min() >= 20)
        return x, [f"{v:g}" for v in x], log
    return np.arange(len(values), dtype=float), [label(v, 20) for v in values], False


@styled
def against(
    axis: str,
    values: list,
    groups: dict[str, list[dict | None]],
    path,
    *,
    ylabel: str,
    scale: float = 1.0,
    bounds: dict[str, list[float | None]] | None = None,
    bound_label: str = "",
) -> Path:
    """:func:`against_figure` written to ``path``."""
    fig = against_figure(axis, values, groups, ylabel=ylabel, scale=scale, bounds=bounds, bound_label=bound_label)
    return save(fig, path)


@styled
def against_figure(
    axis: str,
    values: list,
    groups: dict[str, list[dict | None]],
    *,
    ylabel: str,
    scale: float = 1.0,
    bounds: dict[str, list[float | None]] | None = None,
    bound_label: str = "",
):
    """A statistic (mean or rate with its ci95) against a swept value, one line per group (the values
    of the other axes); ``bounds``: per group a reference per swept value (1 - p), dashed in its colour."""
    fig = figure((6.4, 3.6))
    ax = fig.add_subplot()
    x, ticks, log = _x(values)
    width = 0.03 if log else 0.012 * (x.max() - x.min() if len(x) > 1 else 1.0)
    colours: dict[str, str] = {}
    for g, (name, stats) in enumerate(groups.items()):
        shift = g - (len(groups) - 1) / 2
        xs = x * (1 + width) ** shift if log else x + width * shift
        means = [None if s is None else s.get("mean", s.get("rate")) for s in stats]
        y = np.array([np.nan if m is None else scale * m for m in means], dtype=float)
        lo = np.array([np.nan if s is None or not s.get("ci95") else scale * s["ci95"][0] for s in stats], dtype=float)
        hi = np.array([np.nan if s is None or not s.get("ci95") else scale * s["ci95"][1] for s in stats], dtype=float)
        err = [np.maximum(0, np.nan_to_num(y - lo)), np.maximum(0, np.nan_to_num(hi - y))]
        line = ax.errorbar(
            xs, y, yerr=err, marker="o", ms=4, capsize=4, lw=1.3, label=label(name, 60) if name else None
        )
        colours[name] = line.lines[0].get_color()
    # a reference drawn once per distinct series: groups that share one (every estimator at one
    # threshold) share its line and its legend entry
    shared: dict[tuple, list[str]] = {}
    for name, ref in (bounds or {}).items():
        if ref is not None and name in groups:
            shared.setdefault(tuple(np.nan if v is None else scale * v for v in ref), []).append(name)
    for series, names in shared.items():
        alone = len(shared) == 1
        ax.plot(
            x,
            np.array(series, dtype=float),
            "--",
            color="0.35" if len(names) > 1 else colours[names[0]],
            lw=1.1,
            label=label(bound_label if alone or not any(names) else f"{bound_label} ({', '.join(names)})", 60),
        )
    if log:
        ax.set_xscale("log")
    ax.set_xticks(x, ticks)
    ax.minorticks_off()
    ax.set_xlabel(label(axis))
    ax.set_ylabel(label(ylabel, 60))
    if len(groups) > 1 or bounds is not None:
        ax.legend(fontsize=8, frameon=False)
    return fig
