"""Campaigns: many seeded missions over one built model, and their statistics (means with
t-intervals, rates with Wilson intervals).

:func:`fly_campaign` flies the missions one after another in this process; :mod:`twinguard.verifier.campaign`
flies them on a Dask cluster. Both read each finished log back through :func:`mission_entry` and
compute campaign.json with :func:`statistics`, so the two give the same document."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy import stats

from twinguard.verifier.core import schemas
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.locks import hold
from twinguard.verifier.core.missionlog import read_log

from .loop import Mission
from .model import MissionModel
from .settings import MissionSettings


def mean_ci(xs: Sequence[float | None], lower: float | None = None) -> dict:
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


def median(xs: Sequence[float | None]) -> float | None:
    a = [x for x in xs if x is not None]
    return float(np.median(a)) if a else None


def wilson(k: int, n: int) -> dict:
    """A rate k/n with its Wilson score interval."""
    if n == 0:
        return {"k": 0, "n": 0, "rate": None, "ci95": None}
    z = 1.959963984540054
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return {"k": k, "n": n, "rate": p, "ci95": [max(0.0, centre - half), min(1.0, centre + half)]}


def log_name(seed: int) -> str:
    """The file of mission ``seed`` in a campaign folder."""
    return f"mission-seed{seed}.jsonl"


def switches(steps: list[dict], actions: dict) -> dict:
    """How often a mission changed its mind: ``manoeuvre`` counts the steps whose decided manoeuvre
    class (gentle, aggressive, ...) differs from the step before's, ``policy`` the steps whose kind
    of flown policy (min_cost, safest, constrained) differs."""
    decided = [r["decision"] for r in steps if r.get("decision")]
    kinds = [(actions.get(d["action"]) or {}).get("manoeuvre", d["action"]) for d in decided]
    policies = [d.get("policy") for d in decided]
    changed = lambda xs: sum(1 for a, b in zip(xs, xs[1:]) if a != b)
    return {"manoeuvre": changed(kinds), "policy": changed(policies)}


def mission_entry(seed: int, summary: dict, log: Path) -> dict:
    """A mission's line in campaign.json: its summary (without wall-clock fields) and what its log
    says about its decisions."""
    header, steps, _, _ = read_log(log, repair=False)
    entry = {"seed": seed, **{k: v for k, v in summary.items() if k not in ("kind", "time", "prev", "hash")}}
    entry["switches"] = switches(steps, (header.get("scenario_context") or {}).get("actions") or {})
    return entry


def fly_campaign(
    mm: MissionModel,
    settings: MissionSettings,
    runs: int,
    seed0: int,
    out_dir: Path,
    progress: Callable[[int, dict], None] | None = None,
) -> dict:
    """``runs`` missions with seeds seed0, seed0 + 1, ..., one after another in this process; each
    keeps its own log in ``out_dir`` (an existing finished log is checked and read back)."""
    if runs < 1:
        raise UsageError(f"--runs must be at least 1, got {runs}")
    out_dir = Path(out_dir)
    entries = []
    with hold(out_dir):  # the folder is this series' from its first mission to its last
        for i in range(runs):
            seed = seed0 + i
            path = out_dir / log_name(seed)
            summ = Mission(mm, replace(settings, seed=seed), path).run(resume=True)
            entries.append(mission_entry(seed, summ, path))
            if progress:
                progress(i + 1, entries[-1])
    return statistics(mm.scenario.name, mm.parameters, settings, seed0, entries)


def statistics(
    scenario: str,
    parameters: list[str],
    settings: MissionSettings,
    seed0: int,
    missions: list[dict],
    failed: Sequence[dict] = (),
) -> dict:
    """campaign.json: the statistics of the missions' entries (:func:`mission_entry`, in seed order);
    ``failed``: the missions that could not be flown ({"seed", "error"}), left out of every statistic."""
    n = len(missions)
    outcomes = [s["outcome"] for s in missions]
    errors = {}
    for p in parameters:
        errs = [s["posteriors"][p].get("error") for s in missions]
        errors[p] = {
            "signed": mean_ci(errs),
            "absolute": mean_ci([abs(e) for e in errs if e is not None], lower=0.0),
            "true": settings.true_q[p] if settings.true_q else None,
        }
    split = lambda key: [(s.get("initial_cost_split") or {}).get(key) for s in missions]
    total = [s["cost_reduction_percent"] for s in missions]
    manoeuvre = split("manoeuvre_cost_reduction_percent")
    return {
        "kind": "campaign",
        "schema": schemas.CAMPAIGN,
        "scenario": scenario,
        "runs": n + len(failed),
        "seeds": [seed0, seed0 + n + len(failed) - 1],
        "settings": {k: v for k, v in settings.to_dict().items() if k != "seed"},
        "initial_expected_cost": mean_ci([s["initial_expected_cost"] for s in missions]),
        "actual_cost": mean_ci([s["actual_cost"] for s in missions]),
        # missions cut short by the step limit state no reduction and are left out of its mean
        "cost_reduction_percent": mean_ci(total),
        "expected_failure_cost": mean_ci(split("expected_failure_cost")),
        "manoeuvre_cost_reduction_percent": mean_ci(manoeuvre),
        "median_cost_reduction_percent": {"total": median(total), "manoeuvre": median(manoeuvre)},
        "steps": mean_ci([float(s["steps"]) for s in missions]),
        "goal_rate": wilson(outcomes.count("goal"), n),
        "crash_rate": wilson(outcomes.count("crash"), n),
        "runs_with_alerts": sum(1 for s in missions if s["alerts"]),
        "switches": {
            k: mean_ci([float(s["switches"][k]) for s in missions if "switches" in s], lower=0.0)
            for k in ("manoeuvre", "policy")
        },
        "posterior_error": errors,
        "missions": missions,
        "failed": list(failed),
    }
