"""Campaigns: many seeded missions over one built model, and their statistics (means with
t-intervals, rates with Wilson intervals)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

import numpy as np
from scipy import stats

from verifier.core.errors import UsageError

from .loop import Mission
from .model import MissionModel


def mean_ci(xs: list[float], lower: float | None = None) -> dict:
    """Mean and t-interval; ``lower`` clips the interval at a bound the quantity cannot cross."""
    a = np.asarray([x for x in xs if x is not None], dtype=float)
    n = len(a)
    if n == 0:
        return {"n": 0, "mean": None, "ci95": None, "sd": None}
    m = float(a.mean())
    if n == 1:
        return {"n": 1, "mean": m, "ci95": None, "sd": None}
    sd = float(a.std(ddof=1))
    h = float(stats.t.ppf(0.975, n - 1) * sd / math.sqrt(n))
    lo = m - h if lower is None else max(lower, m - h)
    return {"n": n, "mean": m, "ci95": [lo, m + h], "sd": sd}


def wilson(k: int, n: int) -> dict:
    """A rate k/n with its Wilson score interval."""
    if n == 0:
        return {"k": 0, "n": 0, "rate": None, "ci95": None}
    z = 1.959963984540054
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return {"k": k, "n": n, "rate": p, "ci95": [max(0.0, centre - half), min(1.0, centre + half)]}


def campaign(mm: MissionModel, settings: dict, runs: int, seed0: int, out_dir: Path,
             progress: Callable[[int, dict], None] | None = None) -> dict:
    """``runs`` missions with seeds seed0, seed0 + 1, ...; each keeps its own log in ``out_dir``."""
    if runs < 1:
        raise UsageError(f"--runs must be at least 1, got {runs}")
    out_dir = Path(out_dir)
    summaries = []
    for i in range(runs):
        seed = seed0 + i
        mission = Mission(mm, {**settings, "seed": seed}, out_dir / f"mission-seed{seed}.jsonl")
        summ = mission.run(resume=True)
        summaries.append({"seed": seed, **{k: v for k, v in summ.items() if k not in ("kind", "time")}})
        if progress:
            progress(i + 1, summaries[-1])
    return statistics(mm, settings, seed0, summaries)


def statistics(mm: MissionModel, settings: dict, seed0: int, summaries: list[dict]) -> dict:
    """campaign.json: the statistics of the missions' summaries."""
    n = len(summaries)
    outcomes = [s["outcome"] for s in summaries]
    errors = {}
    for p in mm.parameters:
        errs = [s["posteriors"][p].get("error") for s in summaries]
        errors[p] = {"signed": mean_ci(errs), "absolute": mean_ci([abs(e) for e in errs if e is not None], lower=0.0),
                     "true": settings["true_q"][p] if settings.get("true_q") else None}
    split = lambda key: [(s.get("initial_cost_split") or {}).get(key) for s in summaries]
    return {
        "kind": "campaign", "scenario": mm.scenario.name, "runs": n, "seeds": [seed0, seed0 + n - 1],
        "settings": {k: v for k, v in settings.items() if k != "seed"},
        "initial_expected_cost": mean_ci([s["initial_expected_cost"] for s in summaries]),
        "actual_cost": mean_ci([s["actual_cost"] for s in summaries]),
        # missions cut short by the step limit state no reduction and are left out of its mean
        "cost_reduction_percent": mean_ci([s["cost_reduction_percent"] for s in summaries]),
        "expected_failure_cost": mean_ci(split("expected_failure_cost")),
        "manoeuvre_cost_reduction_percent": mean_ci(split("manoeuvre_cost_reduction_percent")),
        "steps": mean_ci([float(s["steps"]) for s in summaries]),
        "goal_rate": wilson(outcomes.count("goal"), n),
        "crash_rate": wilson(outcomes.count("crash"), n),
        "runs_with_alerts": sum(1 for s in summaries if s["alerts"]),
        "posterior_error": errors,
        "missions": summaries,
    }
