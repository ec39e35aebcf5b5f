"""The page of a ``twinguard verify`` run: report.html from report.json (and the policy map), with
the verify figures, and report.md (the Markdown safety report)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from twinguard.verifier.core import schemas
from twinguard.verifier.core.errors import UsageError

from . import figures as fg
from ._common import (
    FIGURES,
    add_figure,
    figure_files,
    files,
    href,
    link,
    load_json,
    map_legend,
    prediction_figure,
    scenario_rows,
    write,
)
from ._templates import environment
from ._values import num
from .explanation import explanation_files, explanation_section
from .markdown import render_markdown

RESULT_ROWS = (
    ("max_safety", "best achievable safety Pmax [!crash U goal]"),
    ("min_cost", "minimum expected cost"),
    ("scheduler_safety", "min-cost scheduler: safety"),
    ("scheduler_cost", "min-cost scheduler: expected cost"),
    ("safest_scheduler_safety", "max-safety scheduler: safety"),
)
TONES = {"holds": "good", "goal": "good", "violated": "bad", "error": "bad", "crash": "bad", "inconclusive": "unsure"}
# what the page reads from report.json, and its value when an older report lacks it
_DEFAULTS: tuple[tuple[str, Any], ...] = (
    ("estimates", {}),
    ("results", None),
    ("properties", []),
    ("constrained", None),
    ("certificate", None),
    ("scheduler", None),
    ("scenario", None),
    ("timings", {}),
    ("versions", {}),
    ("from_state", None),
    ("mode", ""),
    ("precision", ""),
    ("threshold", ""),
    ("created", ""),
    ("verdict", ""),
    ("verdict_line", ""),
    ("region", None),
    ("robust", None),
    ("hint", None),
    ("properties_line", None),
    ("properties_verdict", None),
)


def render_verify(run_dir: Path, *, html: bool, md: bool) -> list[Path]:
    """Write report.html (with its figures) and report.md of the verify run in ``run_dir``."""
    report = load_json(run_dir / "report.json")
    if report.get("schema") != schemas.REPORT:
        raise UsageError(
            f"{run_dir / 'report.json'} has schema {report.get('schema')!r}, not {schemas.REPORT}",
            hint="re-run `twinguard verify` with this version to write a current report",
        )
    written = []
    if html:
        written += _verify_html(run_dir, report, md=md)
    if md:
        views, _, _ = explanation_section(run_dir, report.get("scenario"), draw=False)
        written.append(write(run_dir / "report.md", render_markdown(report, views)))
    return written


def _verify_html(run_dir: Path, r: dict, *, md: bool) -> list[Path]:
    for key, default in _DEFAULTS:
        r.setdefault(key, default)
    figs, notes = _verify_figures(run_dir, r)
    explanations, explained, ex_notes = explanation_section(run_dir, r.get("scenario"), draw=True)
    notes += ex_notes
    model = r.get("model") or {}
    links, links_text = {"report.json": "report.json"}, {}
    prism = link(run_dir, model.get("prism"))
    if prism:
        links["prism"], links_text["prism"] = href(prism), prism
    sched = link(run_dir, (r.get("scheduler") or {}).get("path"))
    if sched:
        links["scheduler"], links_text["scheduler"] = href(sched), sched
    listed = files(run_dir, _file_entries(run_dir, r, prism, sched), also=("report.md",) if md else ())
    page = (
        environment(True)
        .get_template("report.html.j2")
        .render(
            r=r,
            tone=TONES.get(str(r.get("verdict")), "unsure"),
            figures=figs,
            notes=notes,
            measures=_risk_measures(r),
            result_rows=RESULT_ROWS,
            scenario_rows=scenario_rows(r.get("scenario")),
            links=links,
            links_text=links_text,
            files=listed + figure_files(figs + explained),
            explanations=explanations,
        )
    )
    return [f["path"] for f in figs + explained] + [write(run_dir / "report.html", page)]


def _risk_measures(r: dict) -> dict[str, dict]:
    """MAP, mean, VaR and CVaR of every parameter's posterior (those that have a valid one)."""
    measures = {}
    for name, e in (r.get("estimates") or {}).items():
        post = e.get("posterior") if isinstance(e, dict) else None
        if isinstance(post, dict):
            try:
                measures[name] = fg.risk_measures((post["alpha"], post["beta"]), num(e.get("alpha") or 0.25))
            except (UsageError, KeyError, TypeError, ValueError):
                pass
    return measures


def _file_entries(run_dir: Path, r: dict, prism: str | None, sched: str | None) -> list[tuple]:
    """(file name, what it is) of every file a verify run may hold, in the page's order."""
    entries = [
        ("report.json", f"the report as data ({r.get('schema') or schemas.REPORT})"),
        ("report.md", "the report as Markdown"),
        (prism, "the PRISM model that was checked"),
        (Path(prism).with_suffix(".props").name if prism else None, "its properties"),
        (sched, "the exported scheduler"),
    ]
    c = r.get("constrained")
    c = c if isinstance(c, dict) else {}
    for key in ("optimal", "deterministic", "safest"):
        s = (c.get(key) or {}).get("scheduler") if isinstance(c.get(key), dict) else None
        if isinstance(s, dict):
            entries.append((link(run_dir, s.get("path")), f"the {key} scheduler"))
    entries.append((link(run_dir, r.get("policy_map")), "the policy map as data"))
    entries.append(("prediction.json", "the twin's predicted damage distributions"))
    entries.append(("scheduler_min_cost.json", "the min-cost scheduler"))
    entries += [(p.name, "why the verdict: crash paths, critical states, witness") for p in explanation_files(run_dir)]
    return entries


def _verify_figures(run_dir: Path, r: dict) -> tuple[list[dict], list[str]]:
    figdir = run_dir / FIGURES
    figs: list[dict] = []
    notes: list[str] = []
    scenario = r.get("scenario")
    pm = link(run_dir, r.get("policy_map"))
    if pm and scenario:
        doc = load_json(run_dir / pm)
        where = ", ".join(f"{k}={v}" for k, v in (doc.get("initial") or {}).items())
        add_figure(
            figs,
            notes,
            "policy_map",
            f"Policy map of the {doc.get('objective', 'min_cost')} scheduler: the chosen action in every "
            f"decision state, at the initial damage levels (state {where}) and at higher damage levels. "
            + map_legend(scenario),
            "policy map",
            lambda name: fg.policy_map(doc, scenario, figdir / name),
        )
    items = _beta_items(r.get("estimates") or {})
    if items:
        alpha = ", ".join(sorted({f"{num(it['alpha']):g}" for it in items}))
        add_figure(
            figs,
            notes,
            "betas",
            f"Beta prior and posterior of each damage probability with the posterior's MAP, VaR and CVaR "
            f"(upper tail alpha = {alpha}) marked; the model is instantiated with the estimate.",
            "Beta distributions with risk measures",
            lambda name: fg.betas(items, figdir / name),
        )
    c = r.get("constrained")
    if isinstance(c, dict) and c.get("pareto"):
        marks = {k: c[k] for k in ("optimal", "deterministic", "safest") if isinstance(c.get(k), dict)}
        add_figure(
            figs,
            notes,
            "pareto",
            "Pareto front of expected cost against P[!crash U goal] (Storm's multi-objective vertices), "
            "with the threshold and the chosen schedulers.",
            "Pareto front cost vs safety",
            lambda name: fg.pareto(
                c["pareto"], figdir / name, threshold=c.get("threshold", r.get("threshold")), marks=marks
            ),
        )
    prediction_figure(run_dir, figs, notes)
    return figs, notes


def _beta_items(estimates: dict) -> list[dict]:
    """The betas() items of the report's estimates (those with a posterior)."""
    items = []
    for name, e in estimates.items():
        if not isinstance(e, dict):
            continue
        post = e.get("posterior")
        if not isinstance(post, dict):
            continue
        prior = e.get("prior") if isinstance(e.get("prior"), dict) else None
        items.append(
            {
                "name": name,
                "prior": (prior["alpha"], prior["beta"]) if prior else None,
                "posterior": (post["alpha"], post["beta"]),
                "alpha": e.get("alpha") or 0.25,
                "estimator": e.get("estimator"),
                "estimate": e.get("value"),
            }
        )
    return items
