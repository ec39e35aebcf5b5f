"""The page of a ``twinguard monitor`` run: report.html and report.md from the mission log (and
the policy maps, sensors.json, prediction.json beside it), with the mission figures."""

from __future__ import annotations

import math
import statistics
from pathlib import Path
from typing import TypeGuard

import numpy as np

from twinguard.verifier.core import schemas
from twinguard.verifier.core.bounds import verdict_of
from twinguard.verifier.core.missionlog import read_log, strip_internal
from twinguard.verifier.core.options import point_estimator

from . import figures as fg
from ._common import (
    FIGURES,
    add_figure,
    figure_files,
    files,
    href,
    load_json,
    map_legend,
    prediction_figure,
    scenario_rows,
    write,
)
from ._templates import beta_text, bounds_text, environment, num_text, plural, state_text
from ._values import num
from .explanation import explanation_files, explanation_section
from .shield import shield_figures, shield_view


def render_mission(run_dir: Path, log: Path, *, html: bool, md: bool) -> list[Path]:
    """Write report.html and report.md (with the figures) of the mission logged in ``log``."""
    header, steps, summary, notes = read_mission_log(log)
    figs, fig_notes = _mission_figures(run_dir, header, steps, summary) if (html or md) else ([], [])
    explanations, explained, ex_notes = explanation_section(run_dir, header.get("scenario_context"), draw=html or md)
    notes = notes + fig_notes + ex_notes
    m = _mission_view(log, header, steps, summary)
    m["policy_tables"] = policy_tables(run_dir, header.get("scenario_context"))
    prism = f"{m['name']}.prism" if m["name"] else None
    listed = files(
        run_dir,
        [
            (log.name, f"the mission log ({header.get('schema') or schemas.MISSION_LOG})"),
            ("report.md", "the report as Markdown"),
            (prism, "the PRISM model"),
            (f"{m['name']}.props", "its properties"),
            ("policy_t0.json", "the policy map at the start, as data"),
            ("policy_final.json", "the policy map at the last planned step, as data"),
            ("prediction.json", "the twin's predicted damage distributions"),
            ("sensors.json", "the strain sensors' confusion matrix and accuracy"),
        ]
        + [
            (p.name, "why the plan of that step: crash paths, critical states, witness")
            for p in explanation_files(run_dir)
        ],
        also=("report.md",) if md else (),
    )
    written = [f["path"] for f in figs + explained]
    if html:
        page = (
            environment(True)
            .get_template("mission.html.j2")
            .render(
                m=m, figures=figs, notes=notes, files=listed + figure_files(figs + explained), explanations=explanations
            )
        )
        written.append(write(run_dir / "report.html", page))
    if md:
        text = (
            environment(False)
            .get_template("mission.md.j2")
            .render(m=m, figures=figs, notes=notes, explanations=explanations)
        )
        written.append(write(run_dir / "report.md", text))
    return written


def read_mission_log(path: Path) -> tuple[dict, list[dict], dict | None, list[str]]:
    """(header, steps, summary or None, notes) of a mission log, read only: a last line cut short by
    a kill is skipped (and noted), never removed from the file."""
    header, steps, summary, notes = read_log(path, repair=False)
    return (
        strip_internal(header),
        [strip_internal(r) for r in steps],
        strip_internal(summary) if summary else None,
        notes,
    )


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


def _mission_view(log: Path, header: dict, steps: list[dict], summary: dict | None) -> dict:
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


# --------------------------------------------------------------------------------------------
# figures


def _mission_figures(run_dir: Path, header: dict, steps: list[dict], summary: dict | None):
    figdir = run_dir / FIGURES
    figs: list[dict] = []
    notes: list[str] = []
    scenario = header.get("scenario_context")
    thr = (header.get("settings") or {}).get("threshold")
    add_figure(
        figs,
        notes,
        "mission_cost",
        "Expected cost-to-go of the flown policy (sound bounds shaded) and the actual cumulative cost per step; "
        "alert steps are shaded red.",
        "mission cost per step",
        lambda name: fg.mission_cost(
            steps, figdir / name, initial_expected=(summary or {}).get("initial_expected_cost")
        ),
    )
    add_figure(
        figs,
        notes,
        "mission_safety",
        "P[!crash U goal] of the flown policy at every planned step with its sound bounds, the best "
        "achievable safety and the threshold.",
        "safety per step",
        lambda name: fg.mission_safety(steps, figdir / name, threshold=thr),
    )
    add_figure(
        figs,
        notes,
        "mission_actions",
        "The action taken at every step: direction (or manoeuvre) and its manoeuvre colour; outlined "
        "markers where another policy than the min-cost one was flown.",
        "actions per step",
        lambda name: fg.mission_actions(steps, scenario, figdir / name),
    )
    shield_figures(figs, notes, figdir, header, steps)
    _betas_figure(figs, notes, figdir, header, steps, summary)
    _policy_figures(figs, notes, run_dir, scenario)
    _confusion_figure(figs, notes, run_dir)
    _state_figure(figs, notes, figdir, steps)
    prediction_figure(run_dir, figs, notes)
    return figs, notes


def _betas_figure(figs, notes, figdir: Path, header: dict, steps: list[dict], summary: dict | None) -> None:
    settings = header.get("settings") or {}
    priors = header.get("priors") or {}
    final = (summary or {}).get("posteriors") or (steps[-1].get("posteriors") if steps else {}) or {}
    last_est = (steps[-1].get("estimates") if steps else {}) or {}
    true_q = settings.get("true_q") or {}
    items = []
    for p, d in final.items():
        if not isinstance(d, dict) or not {"alpha", "beta"} <= set(d):
            continue
        pr = priors.get(p)
        items.append(
            {
                "name": p,
                "prior": (pr["alpha"], pr["beta"]) if isinstance(pr, dict) else None,
                "posterior": (d["alpha"], d["beta"]),
                "alpha": settings.get("alpha") or 0.25,
                "estimator": point_estimator(settings.get("estimator") or ""),
                "estimate": d.get("estimate", last_est.get(p)),
                "true": d.get("true", true_q.get(p)),
            }
        )
    if items:
        add_figure(
            figs,
            notes,
            "betas",
            f"Beta prior and final posterior of each damage probability, with the posterior's MAP, VaR and "
            f"CVaR (alpha = {num(settings.get('alpha') or 0.25):g}) and the true value marked.",
            "prior and posterior Beta distributions",
            lambda name: fg.betas(items, figdir / name),
        )


def _policy_figures(figs, notes, run_dir: Path, scenario: dict | None) -> None:
    for fname, what in (("policy_t0.json", "at the start"), ("policy_final.json", "at the last planned step")):
        if not (run_dir / fname).is_file() or not scenario:
            continue
        doc = load_json(run_dir / fname)
        init = doc.get("initial") or {}
        add_figure(
            figs,
            notes,
            Path(fname).stem,
            f"Policy map {what} ({doc.get('objective', '')}; state "
            f"{', '.join(f'{k}={v}' for k, v in init.items())}) at the damage levels of that time and "
            f"higher ones. " + map_legend(scenario),
            f"policy map {what}",
            lambda name, doc=doc: fg.policy_map(doc, scenario, run_dir / FIGURES / name),
        )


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


def _confusion_figure(figs, notes, run_dir: Path) -> None:
    sensors = run_dir / "sensors.json"
    if not sensors.is_file():
        return
    from types import SimpleNamespace

    doc = load_json(sensors)

    def draw(name):
        counts = np.asarray(doc["counts"], dtype=float)
        conf = SimpleNamespace(
            matrix=counts / counts.sum(axis=1, keepdims=True),
            levels=int(doc["levels"]),
            **{k: float(doc[k]) for k in ("accuracy", "accuracy_z1", "accuracy_z2")},
        )
        return fg.styled(fg.plot_confusion)(conf, run_dir / FIGURES / name)

    add_figure(
        figs,
        notes,
        "confusion",
        f"Confusion matrix of the strain-based state estimate ({doc.get('n_realisations')} noisy "
        f"realisations per state): accuracy {num(doc.get('accuracy')):.4f}, z1 "
        f"{num(doc.get('accuracy_z1')):.4f}, z2 {num(doc.get('accuracy_z2')):.4f}.",
        "confusion matrix of the state estimate",
        draw,
    )


def _state_figure(figs, notes, figdir: Path, steps: list[dict]) -> None:
    twin = [s for s in steps if isinstance(s.get("twin"), dict)]
    if not twin:
        return

    def draw(name):
        times = [s["t"] for s in twin]
        truth = [[s["twin"]["truth"]["z1"], s["twin"]["truth"]["z2"]] for s in twin]
        est = [[s["twin"]["estimate"]["z1"], s["twin"]["estimate"]["z2"]] for s in twin]
        fm = [s["twin"].get("filtered_mean") for s in twin]
        filtered = fm if all(isinstance(m, (list, tuple)) and len(m) == 2 for m in fm) else None
        return fg.styled(fg.plot_state_evolution)(times, truth, est, filtered, figdir / name)

    add_figure(
        figs,
        notes,
        "state_evolution",
        "Damage state of the digital twin over the mission: z1 and z2, truth against the sensor-based "
        "estimate (and the filtered mean).",
        "state evolution z1, z2",
        draw,
    )
