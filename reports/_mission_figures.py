"""The figures of the page of a ``twinguard monitor`` run: cost, safety and actions per step, the
shield's, the Beta priors and posteriors, the policy maps, the sensors' confusion matrix, the damage
state's evolution and the twin's prediction (a figure the data cannot support becomes a note)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twinguard.verifier.core.options import point_estimator

from . import figures as fg
from ._common import FIGURES, add_figure, load_json, map_legend, prediction_figure
from ._values import num
from .shield import shield_figures


def mission_figures(
    run_dir: Path, header: dict, steps: list[dict], summary: dict | None
) -> tuple[list[dict], list[str]]:
    """(figures, notes): every figure of the mission the log and the run's files support, drawn into
    ``run_dir/figures``; a note for each one the data cannot support."""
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
