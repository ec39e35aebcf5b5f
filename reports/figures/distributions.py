"""Figures of distributions over the damage probabilities: Beta priors and posteriors with their
risk measures, and the Pareto front of expected cost against safety."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from twinguard.verifier.core import risk

from .._values import num
from ._style import figure, label, save, styled

_MARKS = (("MAP", "tab:green", "-"), ("VaR", "tab:orange", "--"), ("CVaR", "tab:red", "-."))
_PARETO_MARKS = {
    "optimal": ("*", "tab:red", 13),
    "safest": ("D", "tab:green", 7),
    "deterministic": ("s", "tab:orange", 7),
}


def risk_measures(alpha_beta: Sequence[float], alpha: float) -> dict[str, float]:
    """MAP, mean, VaR and CVaR (upper tail ``alpha``) of Be(a, b)."""
    d = risk.Beta(float(alpha_beta[0]), float(alpha_beta[1]))
    return {"MAP": risk.map_estimate(d), "mean": risk.mean(d), "VaR": risk.var(d, alpha), "CVaR": risk.cvar(d, alpha)}


@styled
def betas(items: list[dict], path) -> Path | None:
    """One panel per parameter: prior and posterior pdf, MAP, VaR and CVaR (at the item's alpha) of
    the posterior marked, the estimate used and the true value when known.  Items:
    ``{name, prior: (a, b) | None, posterior: (a, b), alpha, estimator?, estimate?, true?}``."""
    items = [it for it in items if it.get("posterior")]
    if not items:
        return None
    fig = figure((3.6 * len(items) + 0.3, 3.2))
    axes = np.atleast_1d(fig.subplots(1, len(items), squeeze=False)[0])
    for ax, it in zip(axes, items):
        _beta_panel(ax, it)
    return save(fig, path)


def _beta_panel(ax, it: dict) -> None:
    from scipy import stats

    post = tuple(float(v) for v in it["posterior"])
    prior = tuple(float(v) for v in it["prior"]) if it.get("prior") else None
    alpha = float(it.get("alpha") or 0.25)
    rm = risk_measures(post, alpha)
    tops = [stats.beta.ppf(0.999, *post), rm["CVaR"]]
    if prior:
        tops.append(stats.beta.ppf(0.999, *prior))
    if it.get("true") is not None:
        tops.append(num(it["true"]))
    hi = min(1.0, 1.15 * max(v for v in tops if not math.isnan(v)))
    x = np.linspace(0.0, hi, 600)
    same = prior is not None and np.allclose(prior, post)
    if prior and not same:
        ax.plot(
            x, stats.beta.pdf(x, *prior), color="0.45", ls="--", lw=1.2, label=f"prior Be({prior[0]:g}, {prior[1]:g})"
        )
    y = stats.beta.pdf(x, *post)
    what = "prior = posterior" if same else "posterior"
    ax.plot(x, y, color="black", lw=1.6, label=f"{what} Be({post[0]:g}, {post[1]:g})")
    ax.fill_between(
        x, 0, y, where=x >= rm["VaR"], color="tab:red", alpha=0.12, lw=0, label=f"upper tail, alpha = {alpha:g}"
    )
    for key, colour, ls in _MARKS:
        ax.axvline(rm[key], color=colour, ls=ls, lw=1.3, label=f"{key} {rm[key]:.4f}")
    if it.get("true") is not None and not math.isnan(num(it["true"])):
        ax.axvline(num(it["true"]), color="tab:purple", ls=":", lw=1.6, label=f"true {num(it['true']):.4f}")
    est = num(it.get("estimate"))
    if not math.isnan(est) and not any(abs(est - rm[k]) < 1e-12 for k, _, _ in _MARKS):
        ax.axvline(
            est,
            color="tab:blue",
            ls=(0, (1, 1)),
            lw=1.3,
            label=f"estimate ({label(it.get('estimator') or '?', 12)}) {est:.4f}",
        )
    ax.set_xlim(0, hi)
    ax.set_ylim(bottom=0)
    ax.set_xlabel("q")
    ax.set_ylabel("density")
    ax.set_title(label(it["name"]))
    ax.legend(loc="upper right", fontsize=7)


@styled
def pareto(
    points: list[dict], path, *, threshold: float | None = None, marks: dict[str, dict] | None = None
) -> Path | None:
    """Expected cost vs safety of the Pareto vertices; the threshold and chosen schedulers marked."""
    pts = sorted((num(p.get("cost")), num(p.get("safety"))) for p in points or () if isinstance(p, dict))
    pts = [p for p in pts if math.isfinite(p[0]) and math.isfinite(p[1])]
    if not pts:
        return None
    fig = figure((5.6, 3.8))
    ax = fig.add_subplot()
    xs, ys = zip(*pts)
    ax.plot(xs, ys, "-o", color="tab:blue", ms=4, lw=1.2, label="Pareto vertices")
    if threshold is not None and math.isfinite(num(threshold)):
        ax.axhline(num(threshold), color="crimson", ls="--", lw=1.2, label=f"threshold {num(threshold):g}")
    for name, m in (marks or {}).items():
        if not isinstance(m, dict):
            continue
        c, s = num(m.get("cost")), num(m.get("safety"))
        if math.isfinite(c) and math.isfinite(s):
            marker, colour, size = _PARETO_MARKS.get(name, ("^", "0.3", 7))
            ax.plot(
                c,
                s,
                marker,
                color=colour,
                ms=size,
                mfc="none" if name == "deterministic" else colour,
                ls="none",
                label=f"{label(name)} ({c:.4g}, {s:.6f})",
            )
    ax.set_xlabel("expected cost")
    ax.set_ylabel("P[!crash U goal]")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    return save(fig, path)
