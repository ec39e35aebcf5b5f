"""The page of a ``twinguard campaign`` folder (campaign.json, the mission logs, timings.json), and
what the sweep's page (:mod:`.sweep_html`) shares with it: a statistic with its interval as text,
a document checked for its schema, the missions' timings."""

from __future__ import annotations

from pathlib import Path

from twinguard.verifier.core import schemas
from twinguard.verifier.core.errors import TwinguardError, UsageError
from twinguard.verifier.core.jsonread import loads
from twinguard.verifier.core.missionlog import read_log

from ._common import FIGURES, add_figure, figure_files, files, load_json, write
from ._templates import environment, setting_text
from .figures import statistics as cf


def ci_text(d: dict | None, fmt: str = "{:.2f}", scale: float = 1.0) -> tuple[str, str]:
    """(value, "[low, high]") of a statistic (its mean or rate, scaled and formatted); "n/a" without one."""
    v = d.get("mean", d.get("rate")) if d else None
    if d is None or v is None:
        return "n/a", ""
    ci = d.get("ci95")
    return fmt.format(scale * v), (f"[{fmt.format(scale * ci[0])}, {fmt.format(scale * ci[1])}]" if ci else "")


def checked_document(path: Path, schema: str) -> dict:
    """The JSON document in ``path``; a UsageError when it does not name ``schema``."""
    doc = load_json(path)
    if doc.get("schema") != schema:
        raise UsageError(
            f"{path} has schema {doc.get('schema')!r}, not {schema}",
            hint="re-run the campaign or sweep with this twinguard to write it again",
        )
    return doc


def mission_timings(folder: Path) -> dict:
    """The missions' wall-clock figures of the folder's timings.json (seed -> figures); empty without one."""
    try:
        return dict(loads((folder / "timings.json").read_text(encoding="utf-8")).get("missions") or {})
    except (OSError, ValueError, AttributeError):
        return {}


def _headline(doc: dict) -> tuple[str, str]:
    red, red_ci = ci_text(doc["cost_reduction_percent"])
    man, man_ci = ci_text(doc["manoeuvre_cost_reduction_percent"])
    g, g_ci = ci_text(doc["goal_rate"], "{:.1f}", 100)
    c, c_ci = ci_text(doc["crash_rate"], "{:.1f}", 100)
    failed = len(doc.get("failed") or ())
    text = (
        f"{doc['runs']} missions: goal {g} % {g_ci}, crash {c} % {c_ci}; cost reduction {red} % {red_ci}, "
        f"manoeuvre cost only {man} % {man_ci}; {doc['runs_with_alerts']} with an alert"
        + (f"; {failed} not flown (failed)" if failed else "")
    )
    tone = "bad" if (doc["crash_rate"]["k"] or failed) else ("unsure" if doc["runs_with_alerts"] else "good")
    return text, tone


def _summary_table(doc: dict) -> dict:
    rows = []
    for name, key, fmt, scale in (
        ("initial expected cost (t = 0, prior)", "initial_expected_cost", "{:.2f}", 1),
        ("of which expected failure cost", "expected_failure_cost", "{:.2f}", 1),
        ("actual total cost", "actual_cost", "{:.2f}", 1),
        ("cost reduction, total (%)", "cost_reduction_percent", "{:.2f}", 1),
        ("cost reduction, manoeuvre cost only (%)", "manoeuvre_cost_reduction_percent", "{:.2f}", 1),
        ("steps flown", "steps", "{:.1f}", 1),
        ("goal rate (%)", "goal_rate", "{:.1f}", 100),
        ("crash rate (%)", "crash_rate", "{:.1f}", 100),
    ):
        v, ci = ci_text(doc.get(key), fmt, scale)
        rows.append([name, v, ci])
    for k, d in (doc.get("switches") or {}).items():
        rows.append([f"{k} switches per mission", *ci_text(d, "{:.2f}")])
    for p, e in doc["posterior_error"].items():
        rows.append([f"{p}: posterior mean - true", *ci_text(e["signed"], "{:+.4f}")])
        rows.append([f"{p}: |posterior mean - true|", *ci_text(e["absolute"], "{:.4f}")])
    med = doc.get("median_cost_reduction_percent") or {}
    for k in ("total", "manoeuvre"):
        if med.get(k) is not None:
            rows.append([f"median cost reduction, {k} (%)", f"{med[k]:.2f}", ""])
    return {
        "id": "summary",
        "title": "Statistics over the missions",
        "header": ["quantity", "mean", "95 % CI"],
        "rows": rows,
        "text_columns": 1,
        "compact": False,
        "note": "Means with t-intervals, rates with Wilson intervals; the total expected cost prices a crash at "
        "the failure cost, the manoeuvre-only reduction leaves that part out.",
    }


def _mission_table(doc: dict, timings: dict) -> dict:
    params = list(doc["posterior_error"])
    rows = []
    for m in doc["missions"]:
        split = m.get("initial_cost_split") or {}
        f = lambda v, p=2: "" if v is None else f"{v:.{p}f}"
        t = timings.get(str(m["seed"])) or {}
        rows.append(
            [
                m["seed"],
                m["outcome"],
                m["steps"],
                f(m["actual_cost"]),
                f(m.get("cost_reduction_percent")),
                f(split.get("manoeuvre_cost_reduction_percent")),
                m["alerts"],
                (m.get("switches") or {}).get("manoeuvre", ""),
                *[f(m["posteriors"][p].get("error"), 4) for p in params],
                f(t.get("seconds_per_step"), 3),
            ]
        )
    for x in doc.get("failed") or ():
        rows.append([x["seed"], f"failed: {x['error']}", *[""] * (7 + len(params))])
    return {
        "id": "missions",
        "title": f"Missions ({len(rows)})",
        "compact": True,
        "text_columns": 2,
        "header": [
            "seed",
            "outcome",
            "steps",
            "actual cost",
            "reduction %",
            "manoeuvre-only %",
            "alerts",
            "manoeuvre switches",
            *[f"{p} error" for p in params],
            "s per step",
        ],
        "rows": rows,
        "note": "",
    }


def _convergence(folder: Path, doc: dict, notes: list) -> dict[str, list[list[float]]]:
    series: dict[str, list[list[float]]] = {p: [] for p in doc["posterior_error"]}
    for m in doc["missions"]:
        path = folder / f"mission-seed{m['seed']}.jsonl"
        try:
            _, steps, _, _ = read_log(path, repair=False)
        except TwinguardError as e:
            notes.append(f"posterior convergence: {path.name} left out ({e})")
            continue
        for p in series:
            series[p].append(
                [
                    r["posteriors"][p]["alpha"] / (r["posteriors"][p]["alpha"] + r["posteriors"][p]["beta"])
                    for r in steps
                ]
            )
    return series


def render_campaign(folder: Path, *, html: bool = True, md: bool = True) -> list[Path]:
    """report.html of a campaign folder, with its figures in figures/."""
    doc = checked_document(folder / "campaign.json", schemas.CAMPAIGN)
    timings = mission_timings(folder)
    figs: list[dict] = []
    notes: list[str] = []
    missions = doc["missions"]
    out = folder / FIGURES
    add_figure(
        figs,
        notes,
        "campaign-reductions",
        "Cost reduction per mission: of the total expected cost at t = 0 (failure cost x P(crash) included) "
        "and of the manoeuvre cost alone; missions cut short by --steps state none.",
        "histograms of the cost reduction per mission",
        lambda n: cf.reductions(
            [m["cost_reduction_percent"] for m in missions],
            [(m.get("initial_cost_split") or {}).get("manoeuvre_cost_reduction_percent") for m in missions],
            out / n,
        ),
    )
    threshold = doc["settings"].get("threshold")
    add_figure(
        figs,
        notes,
        "campaign-outcomes",
        "Outcome rates with 95 % Wilson intervals; the dashed line is 1 - p, the crash probability the safety "
        "threshold p allows the plan at t = 0.",
        "bars of the goal and crash rates",
        lambda n_: cf.rates(
            [("goal", doc["goal_rate"]), ("crash", doc["crash_rate"])],
            out / n_,
            crash_bound=None if threshold is None else 1 - threshold,
        ),
    )
    params = list(doc["posterior_error"])
    add_figure(
        figs,
        notes,
        "campaign-errors",
        "Final posterior mean minus the true value, per mission.",
        "histograms of the final posterior errors",
        lambda n_: cf.histograms(
            [
                (f"{p}: posterior mean - true", [m["posteriors"][p].get("error") for m in missions], "error", False)
                for p in params
            ],
            out / n_,
        ),
    )
    add_figure(
        figs,
        notes,
        "campaign-switches",
        "Per mission: how often the decided manoeuvre class changed from one step to the next, how often "
        "the kind of flown policy changed (min cost / safest), and the number of alerted steps.",
        "histograms of switches and alerts per mission",
        lambda n_: cf.histograms(
            [
                ("manoeuvre switches", [m.get("switches", {}).get("manoeuvre") for m in missions], "switches", True),
                ("policy switches", [m.get("switches", {}).get("policy") for m in missions], "switches", True),
                ("alerted steps", [m["alerts"] for m in missions], "steps with an alert", True),
            ],
            out / n_,
        ),
    )
    series = _convergence(folder, doc, notes)
    truth = {p: e.get("true") for p, e in doc["posterior_error"].items()}
    add_figure(
        figs,
        notes,
        "campaign-convergence",
        "Posterior mean of each damage probability against the step: mean over the missions and the band "
        "of their 10-90 % quantiles (a mission that ended stops contributing), with the true value.",
        "posterior mean against the step",
        lambda n_: cf.convergence(series, truth, out / n_),
    )
    headline, tone = _headline(doc)
    steps_total = sum(t.get("steps", 0) for t in timings.values())
    secs_total = sum(t.get("seconds", 0.0) for t in timings.values())
    timing_note = (
        f"Per-step time over {len(timings)} missions: {secs_total / steps_total:.3f} s (wall clock, timings.json)."
        if steps_total
        else ""
    )
    summary = _summary_table(doc)
    summary["note"] += (" " + timing_note) if timing_note else ""
    page = {
        "kind": "campaign",
        "name": f"{doc['scenario']} ({doc['settings'].get('estimator')}, "
        f"{doc['settings'].get('mode')} mode, threshold {threshold})",
        "headline": headline,
        "tone": tone,
        "source": "campaign.json",
        "tables": [summary, _settings_table(doc["settings"]), _mission_table(doc, timings)],
    }
    listed = files(
        folder,
        [
            ("campaign.json", f"the statistics ({schemas.CAMPAIGN})"),
            ("timings.json", "wall-clock figures of the missions"),
        ],
    )
    listed += [
        {"name": f"mission-seed{m['seed']}.jsonl", "href": f"mission-seed{m['seed']}.jsonl", "what": "mission log"}
        for m in missions
        if (folder / f"mission-seed{m['seed']}.jsonl").is_file()
    ]
    return written_page(folder, page, figs, notes, listed, html=html)


def written_page(
    folder: Path, page: dict, figs: list[dict], notes: list, listed: list[dict], *, html: bool
) -> list[Path]:
    """The figures' paths, and report.html written from the campaign page's template (a campaign's
    or a sweep's ``page``, its files ``listed``) unless ``html`` is false."""
    written = [f["path"] for f in figs]
    if html:
        text = (
            environment(True)
            .get_template("campaign.html.j2")
            .render(p=page, figures=figs, notes=notes, files=listed + figure_files(figs))
        )
        written.append(write(folder / "report.html", text))
    return written


def _settings_table(settings: dict) -> dict:
    rows = [[k, setting_text(v)] for k, v in settings.items()]
    return {
        "id": "settings",
        "title": "Settings",
        "header": ["setting", "value"],
        "rows": rows,
        "text_columns": 2,
        "compact": True,
        "note": "",
    }
