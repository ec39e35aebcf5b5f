"""The campaign and sweep figures, checked on their drawn artists (issue 24, item 15): histogram
ticks are whole numbers where the quantity is (missions, switches, alerted steps), the legend sits
clear of every bar, and a reference line that several groups share is drawn and listed once."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.patches import Rectangle

from twinguard.reports.figures.statistics import against_figure, histograms_figure, reductions_figure


def _drawn(fig):
    FigureCanvasAgg(fig).draw()
    return fig.canvas.get_renderer()


def _visible_ticks(axis, lo, hi) -> np.ndarray:
    ticks = np.asarray(axis.get_ticklocs(), dtype=float)
    return ticks[(ticks >= lo - 1e-9) & (ticks <= hi + 1e-9)]


def _bars(ax) -> list[Rectangle]:
    return [p for p in ax.patches if isinstance(p, Rectangle) and p.get_height() > 0]


def _clear_of_bars(ax, renderer) -> None:
    legend = ax.get_legend().get_window_extent(renderer)
    for bar in _bars(ax):
        box = bar.get_window_extent(renderer)
        assert not legend.overlaps(box), (legend, box)


# four missions, as `twinguard campaign --runs 4`; counts of 1..4 once gave ticks at 0.5, 1.5, ...
FOUR = [0.0333, 0.0333, 0.0521, 0.0719]
SWITCHES = [[0, 0, 1, 0], [2, 3, 3, 2], [0, 0, 0, 0]]


def test_histogram_ticks_are_whole_where_the_quantity_is():
    fig = histograms_figure(
        [("q_gen: posterior mean - true", FOUR, "error", False)]
        + [(f"switches {i}", xs, "switches", True) for i, xs in enumerate(SWITCHES)]
    )
    _drawn(fig)
    axes = fig.axes
    for ax in axes:
        lo, hi = ax.get_ylim()
        ys = _visible_ticks(ax.yaxis, lo, hi)
        assert len(ys) >= 2 and np.all(ys == np.round(ys)), (ax.get_title(), ys)  # missions: whole
    for ax in axes[1:]:
        lo, hi = ax.get_xlim()
        xs = _visible_ticks(ax.xaxis, lo, hi)
        assert len(xs) >= 1 and np.all(xs == np.round(xs)), (ax.get_title(), xs)


@pytest.mark.parametrize("values", [FOUR, [10.0] * 20, list(np.linspace(-5, 60, 40)), [1, 2, 2, 2, 2, 2, 2, 3]])
def test_the_legend_is_clear_of_every_bar(values):
    fig = reductions_figure(values, values)
    renderer = _drawn(fig)
    for ax in fig.axes:
        assert _bars(ax)
        _clear_of_bars(ax, renderer)


def _legend_entries(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def _rate(r):
    return {"k": 0, "n": 2, "rate": r, "ci95": [0.0, 0.658]}


def test_a_reference_shared_by_every_group_is_listed_once():
    # sweep --set failure.cost=100,300 --set verify.estimator=cvar,map: both estimators at p = 0.9,
    # so 1 - p is one line (it was drawn twice and listed as "1 - p (verify.estimator=cvar)", "... map")
    groups = {"verify.estimator=cvar": [_rate(0.0), _rate(0.0)], "verify.estimator=map": [_rate(0.0), _rate(0.5)]}
    bounds = {name: [0.1, 0.1] for name in groups}
    fig = against_figure(
        "failure.cost", [100, 300], groups, ylabel="crash rate (%)", scale=100, bounds=bounds, bound_label="1 - p"
    )
    _drawn(fig)
    (ax,) = fig.axes
    entries = _legend_entries(ax)
    assert len(entries) == len(set(entries)) and entries.count("1 - p") == 1, entries
    dashed = [line for line in ax.get_lines() if line.get_linestyle() == "--"]
    assert len(dashed) == 1 and list(dashed[0].get_ydata()) == [10.0, 10.0]


def test_references_that_differ_keep_one_entry_each():
    # sweep over failure.cost with verify.threshold=0.85,0.9 as the groups: two different lines
    groups = {"verify.threshold=0.85": [_rate(0.0)] * 2, "verify.threshold=0.9": [_rate(0.0)] * 2}
    bounds = {"verify.threshold=0.85": [0.15, 0.15], "verify.threshold=0.9": [0.1, 0.1]}
    fig = against_figure(
        "failure.cost", [100, 300], groups, ylabel="crash rate (%)", scale=100, bounds=bounds, bound_label="1 - p"
    )
    _drawn(fig)
    entries = _legend_entries(fig.axes[0])
    assert len(entries) == len(set(entries)) == 4, entries
    assert "1 - p (verify.threshold=0.85)" in entries and "1 - p (verify.threshold=0.9)" in entries


def test_the_rates_legend_is_clear_of_the_bars():
    from twinguard.reports.figures.statistics import rates_figure

    rows = [("goal", {"rate": 1.0, "ci95": [0.51, 1.0]}), ("crash", {"rate": 0.0, "ci95": [0.0, 0.49]})]
    fig = rates_figure(rows, crash_bound=0.1)
    renderer = _drawn(fig)
    (ax,) = fig.axes
    assert _legend_entries(ax) == ["1 - p = 10 %"]
    _clear_of_bars(ax, renderer)


def test_the_convergence_steps_are_whole():
    from twinguard.reports.figures.statistics import convergence_figure

    fig = convergence_figure({"q_gen": [[0.09, 0.083, 0.083, 0.083, 0.083]] * 4}, {"q_gen": 0.05})
    _drawn(fig)
    (ax,) = fig.axes
    lo, hi = ax.get_xlim()
    xs = _visible_ticks(ax.xaxis, lo, hi)
    assert len(xs) >= 2 and np.all(xs == np.round(xs)), xs
