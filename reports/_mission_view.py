"""What the page of a ``twinguard monitor`` run shows, as data for its templates: the verdict line
(the outcome, and whether the plan held at every planned step), the summary, posterior, model,
alert and step rows, the stage timings and the policy tables of a model without a map drawing."""

from __future__ import annotations

import math
import statistics
from pathlib import Path
from typing import TypeGuard

from twinguard.verifier.core.bounds import verdict_of
from twinguard.verifier.core.options import point_estimator

from . import figures as fg
from ._common import href, load_json, scenario_rows
from ._templates import beta_text, bounds_text, num_text, plural, state_text
from ._values import num
from .shield import shield_view

# --------------------------------------------------------------------------------------------
# the verdict line


def _is_number(v: object) -> TypeGuard[float]:
    return isinstance(v, (int, float))


def met_threshold(plan: dict, threshold) -> bool:
    """Did the flown policy's certified safety hold against the threshold at this step (the
    verdict rule on its sound bounds)?  False when the lower bound or the threshold is missing or
    not a number; a missing or non-numeric upper bound leaves the lower bound to decide."""
    safety = plan.get("safety") or {}
    low, high = safety.get("lower"), safety.get("upper")
    if not (_is_number(low) and _is_number(threshold)):
        return False
    if not _is_number(high) or math.isnan(high):
        high = low
    return verdict_of({"lower": low, "upper": high}, threshold) == "holds"


def mission_verdict(header: dict, steps: list[dict], summary: dict | None) -> tuple[str, str]:
    """(verdict line, tone): the outcome first, then whether the plan held at every planned step
    (the alerts), with the threshold."""
    thr = (header.get("settings") or {}).get("threshold")
    planned = [s for s in steps if isinstance(s.get("plan"), dict)]
    if thr is None and planned:
        thr = planned[0]["plan"].get("threshold")
    alerts = sum(1 for s in steps if s.get("alert"))
    if summary is not None:
        outcome = str(summary.get("outcome"))
        n = summary.get("steps", len(steps) - 1)
    else:
        outcome = "incomplete"
        n = max(len(steps) - 1, 0)
    ok = sum(1 for s in planned if met_threshold(s["plan"], thr))
    prop = f"P[!crash U goal] >= threshold {thr:g}" if _is_number(thr) else "P[!crash U goal] >= threshold"
    if alerts == 0:
        how = f"the min-cost plan met {prop} at every one of the {plural(len(planned), 'planned step')} (0 alerts)"
    else:
        how = (
            f"the flown policy met {prop} at {ok} of {plural(len(planned), 'planned step')}; "
            f"{plural(alerts, 'alert')} (the min-cost plan was not flown there)"
        )
    line = f"Mission outcome: {outcome.upper()} after {plural(int(n), 'step')} -- {how}"
    if summary is None:
        line += "; the log has no summary (the mission did not finish)"
    tone = "bad" if outcome in ("crash", "incomplete") else "unsure" if alerts or outcome != "goal" else "good"
    return line, tone


# --------------------------------------------------------------------------------------------
# what the templates show


def mission_view(log: Path, header: dict, steps: list[dict], summary: dict | None) -> dict:
    """What the mission's templates show (``m`` in mission.html.j2 and mission.md.j2), from the log."""
    scen = header.get("scenario") or {}
    name = scen.get("name") or (header.get("scenario_context") or {}).get("name") or log.stem
    line, tone = mission_verdict(header, steps, summary)
    params = list(header.get("parameters") or [])
    for s in steps:
        for p in s.get("estimates") or {}:
            if p not in params:
                params.append(p)
    return {
        "name": name,
        "created": header.get("created", ""),
        "verdict_line": line,
        "tone": tone,
        "settings": header.get("settings") or {},
        "point_estimator": point_estimator((header.get("settings") or {}).get("estimator") or ""),
        "summary_rows": _summary_rows(header, steps, summary),
        "posterior_rows": _posterior_rows(header, steps, summary),
        "model_rows": _model_rows(header, name),
        "alerts": _alert_rows(steps),
        "shield": shield_view(header, steps),
        "step_rows": [_step_row(s) for s in steps],
        "param_names": params,
        "timings": _timings(steps),
        "versions": header.get("versions") or {},
        "log_name": log.name,
        "log_href": href(log.name),
    }


def _model_rows(header: dict, name: str) -> list[tuple]:
    scen = header.get("scenario") or {}
    model = header.get("model") or {}
    rows = [
        ("scenario", name),
        ("scenario file", scen.get("path", "")),
        ("scenario sha256", scen.get("sha256", "")),
        (
            "states / transitions / choices",
            f"{model.get('states', '')} / {model.get('transitions', '')} / {model.get('choices', '')}",
        ),
        ("variables", ", ".join(str(v) for v in header.get("variables") or ())),
        ("parameters", ", ".join(str(v) for v in header.get("parameters") or ())),
    ]
    return rows + scenario_rows(header.get("scenario_context"))


def _alert_rows(steps: list[dict]) -> list[dict]:
    return [
        {
            "t": s.get("t"),
            "kind": s["alert"].get("kind", ""),
            "message": s["alert"].get("message", ""),
            "state": state_text(s.get("state")),
            "policy": (s.get("decision") or {}).get("policy", ""),
        }
        for s in steps
        if isinstance(s.get("alert"), dict)
    ]


def _summary_rows(header: dict, steps: list[dict], summary: dict | None) -> list[tuple]:
    if summary is not None:
        rows = [
            ("outcome", summary.get("outcome")),
            ("steps", summary.get("steps")),
            ("initial expected cost", num_text(summary.get("initial_expected_cost"))),
            ("actual cost", num_text(summary.get("actual_cost"))),
            ("cost reduction", f"{num(summary.get('cost_reduction_percent')):.2f} %"),
            ("alerts", summary.get("alerts")),
            ("final state", state_text(summary.get("final_state"))),
        ]
    else:
        last = steps[-1] if steps else {}
        rows = [
            ("outcome", "incomplete (no summary record)"),
            ("steps logged", len(steps)),
            ("last status", last.get("status", "")),
            ("cost so far", num_text(last.get("cumulative_cost"))),
            ("last state", state_text(last.get("state"))),
        ]
    rows.append(("threshold", (header.get("settings") or {}).get("threshold", "")))
    routes = _routes(steps)
    if routes:
        planned = sum(routes.values())
        rows.append(
            (
                "how each decision was certified",
                ", ".join(
                    f"{k} {n} ({100 * n / planned:.0f} %)" for k, n in sorted(routes.items(), key=lambda kv: -kv[1])
                ),
            )
        )
        gaps = [num((s.get("plan") or {}).get("gap")) for s in steps if isinstance(s.get("plan"), dict)]
        gaps = [g for g in gaps if math.isfinite(g)]
        if gaps:
            rows.append(("largest gap of a flown policy to the optimum", f"{100 * max(gaps):.4g} %"))
    return rows


def _routes(steps: list[dict]) -> dict[str, int]:
    """How many planned steps each route certified (full, pipelined, storm)."""
    out: dict[str, int] = {}
    for s in steps:
        plan = s.get("plan")
        if isinstance(plan, dict) and isinstance(plan.get("route"), str):
            out[plan["route"]] = out.get(plan["route"], 0) + 1
    return out


def _final_posteriors(steps: list[dict], summary: dict | None) -> dict:
    """The posteriors at the end of the log: the summary's, else the last step's."""
    final = (summary or {}).get("posteriors") or {}
    if not final and steps:
        final = {k: dict(v) for k, v in (steps[-1].get("posteriors") or {}).items()}
    return final


def trial_counts(steps: list[dict]) -> dict[str, float]:
    """The trials each parameter learnt from over the logged steps: one per panel of a flown
    manoeuvre's class, or per (panel, band) of a state-dependent class (``trial_parameters``), weighted
    by the expected counts of a sensed step (``trial_weights``)."""
    out: dict[str, float] = {}
    for s in steps:
        obs = s.get("observation")
        if not isinstance(obs, dict) or not isinstance(obs.get("trials"), list):
            continue
        n = len(obs["trials"])
        params = obs.get("trial_parameters") or [obs.get("parameter")] * n
        weights = obs.get("trial_weights") or [1.0] * n
        for p, w in zip(params, weights):
            if isinstance(p, str) and isinstance(w, (int, float)):
                out[p] = out.get(p, 0.0) + float(w)
    return out


def _posterior_rows(header: dict, steps: list[dict], summary: dict | None) -> list[dict]:
    """One row per parameter (per band of a state-dependent class): prior, posterior, the trials it
    learnt from, and a note where it learnt from none (a band the panels never were in before a step
    of its class, or a class never flown): its posterior is its prior."""
    priors = header.get("priors") or {}
    true_q = (header.get("settings") or {}).get("true_q") or {}
    counts = trial_counts(steps)
    rows = []
    for p, d in _final_posteriors(steps, summary).items():
        if not isinstance(d, dict):
            continue
        pr = priors.get(p)
        n = counts.get(p, 0.0)
        rows.append(
            {
                "name": p,
                "prior": beta_text(pr) if isinstance(pr, dict) else "",
                "posterior": beta_text(d) if {"alpha", "beta"} <= set(d) else "",
                "trials": n,
                "note": "never observed: prior kept" if n == 0.0 else "",
                "mean": d.get("mean"),
                "map": d.get("map"),
                "estimate": d.get("estimate"),
                "true": d.get("true", true_q.get(p)),
                "error": d.get("error"),
            }
        )
    return rows


def _step_row(s: dict) -> dict:
    plan = s.get("plan")
    plan = plan if isinstance(plan, dict) else {}
    dec = s.get("decision")
    dec = dec if isinstance(dec, dict) else {}
    return {
        "t": s.get("t"),
        "state": state_text(s.get("state")),
        "status": s.get("status", ""),
        "action": dec.get("action") or "",
        "policy": dec.get("policy") or "",
        "route": plan.get("route") or "",
        "gap": _percent(plan.get("gap")),
        "cumulative": s.get("cumulative_cost"),
        "safety": bounds_text(plan.get("safety")),
        "cost_to_go": bounds_text(plan.get("expected_cost_to_go")),
        "estimates": s.get("estimates") or {},
        "alert": (s.get("alert") or {}).get("kind", "") if isinstance(s.get("alert"), dict) else "",
    }


def _percent(v) -> str:
    x = num(v)
    return f"{100 * x:.3g} %" if math.isfinite(x) else ""


def _timings(steps: list[dict]) -> list[dict]:
    """Median and total seconds of every stage the steps timed."""
    stages: dict[str, list[float]] = {}
    for s in steps:
        for k, v in (s.get("timings") or {}).items():
            x = num(v)
            if math.isfinite(x):
                stages.setdefault(k, []).append(x)
    return [{"stage": k, "median": statistics.median(v), "total": math.fsum(v), "n": len(v)} for k, v in stages.items()]


POLICY_ROWS = 120  # rows of a policy table in the report (the file holds them all)


def policy_tables(run_dir: Path, scenario: dict | None) -> list[dict]:
    """The policy maps of a model that has no map drawing (a PRISM model's twin: no grid), as
    tables of states and actions: the first POLICY_ROWS states of each map, as stored."""
    if not scenario or fg.has_map_drawing(scenario):
        return []
    out = []
    for fname, what in (("policy_t0.json", "at the start"), ("policy_final.json", "at the last planned step")):
        if not (run_dir / fname).is_file():
            continue
        doc = load_json(run_dir / fname)
        variables = list(doc.get("variables") or [])
        rows = list(doc.get("states") or [])
        out.append(
            {
                "title": f"Policy {what} ({doc.get('objective', '')})",
                "file": fname,
                "variables": variables,
                "rows": rows[:POLICY_ROWS],
                "more": max(0, len(rows) - POLICY_ROWS),
            }
        )
    return out
