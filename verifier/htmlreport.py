"""HTML (and Markdown) reports of stored runs, with their figures.

:func:`render_run` re-renders a run folder from the run's own files only -- ``report.json`` (and the
policy map) of a ``twinguard verify`` run, ``mission.jsonl`` (and the policy maps, prediction.json)
of a ``twinguard monitor`` run -- so any stored run can be rendered again, anywhere.  It writes

* ``figures/*.svg``  the figures (matplotlib, deterministic SVG, no network),
* ``report.html``    autoescaped HTML from ``reports/report.html.j2`` / ``reports/mission.html.j2``,
  linking the figures and the run's files by relative paths: the folder can be zipped and mailed,
* ``report.md``      for a verify run the Markdown report of :func:`verifier.report.render_markdown`
  (unchanged), for a monitor run the mission Markdown of ``reports/mission.md.j2``.

Rendering is deterministic: the only time on the page is the run's own "created" stamp, so
rendering the same folder twice gives byte-identical files.
"""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path
from urllib.parse import quote

import jinja2
import numpy as np

from generator.errors import UsageError

from . import figures as fg
from .report import SCHEMA, _beta, _num, render_markdown, reports_dir

MISSION_SCHEMA = "twinguard.mission-log/1"
PREDICTION_SCHEMA = "twinguard.prediction/1"
FIGURES = "figures"
RESULT_ROWS = (("max_safety", "best achievable safety Pmax [!crash U goal]"),
               ("min_cost", "minimum expected cost"),
               ("scheduler_safety", "min-cost scheduler: safety"),
               ("scheduler_cost", "min-cost scheduler: expected cost"),
               ("safest_scheduler_safety", "max-safety scheduler: safety"))
TONES = {"holds": "good", "goal": "good", "violated": "bad", "error": "bad", "crash": "bad",
         "inconclusive": "unsure"}


# --------------------------------------------------------------------------------------------
# the entry point

def render_run(run_dir: Path, *, html: bool = True, md: bool = True) -> list[Path]:
    """Draw the figures of the run in ``run_dir`` into ``run_dir/figures/`` and write
    ``report.html`` (``html``) and ``report.md`` (``md``); returns the paths written.  The run kind
    follows from the files present: ``report.json`` (verify) or ``mission.jsonl`` (monitor)."""
    run_dir = Path(run_dir)
    log = None
    if run_dir.is_file():
        if run_dir.name == "report.json":
            run_dir = run_dir.parent
        elif run_dir.suffix == ".jsonl":
            run_dir, log = run_dir.parent, run_dir
        else:
            raise UsageError(f"{run_dir} is a file, not a run folder",
                             hint="pass the folder holding report.json or mission.jsonl")
    if not run_dir.is_dir():
        raise UsageError(f"run folder {run_dir} does not exist",
                         hint="pass the --out folder of `twinguard verify` or the folder of the "
                              "`twinguard monitor --log` file")
    if log is None and (run_dir / "report.json").is_file():
        return _render_verify(run_dir, html=html, md=md)
    log = log or _find_log(run_dir)
    if log is None:
        raise UsageError(f"{run_dir} has neither report.json nor mission.jsonl, so it is not a twinguard run",
                         hint="pass the --out folder of `twinguard verify` or the folder of the "
                              "`twinguard monitor --log` file")
    return _render_mission(run_dir, log, html=html, md=md)


def _find_log(run_dir: Path) -> Path | None:
    if (run_dir / "mission.jsonl").is_file():
        return run_dir / "mission.jsonl"
    logs = []
    for p in sorted(run_dir.glob("*.jsonl")):
        try:
            with open(p, encoding="utf-8") as f:
                first = json.loads(f.readline() or "null")
        except (OSError, ValueError):
            continue
        if isinstance(first, dict) and first.get("schema") == MISSION_SCHEMA:
            logs.append(p)
    if len(logs) > 1:
        raise UsageError(f"{run_dir} holds {len(logs)} mission logs ({', '.join(p.name for p in logs)})",
                         hint="pass the log itself, or keep one mission per folder")
    return logs[0] if logs else None


# --------------------------------------------------------------------------------------------
# shared helpers

def _env(autoescape: bool) -> jinja2.Environment:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(reports_dir())), undefined=jinja2.StrictUndefined,
                             autoescape=autoescape, keep_trailing_newline=True, trim_blocks=False)
    env.globals.update(num=_num, beta=_beta, secs=_secs, num1=_num1, generator_version=_version())
    env.filters["cell"] = _cell
    return env


def _version() -> str:
    try:
        from . import __version__
        return str(__version__)
    except ImportError:       # pragma: no cover
        return "?"


def _secs(v) -> str:
    x = fg.num(v)
    return "" if math.isnan(x) else f"{x:.4f}"


def _num1(v) -> str:
    x = fg.num(v)
    return "" if math.isnan(x) else "inf" if math.isinf(x) else f"{x:.1f}"


def _cell(v) -> str:
    """A value inside a Markdown table cell: no pipes or line breaks that would split the table."""
    return str(v).replace("|", "\\|").replace("\r", " ").replace("\n", " ")


def _load_json(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise UsageError(f"cannot read {path}: {e.strerror or e}") from None
    except ValueError as e:
        raise UsageError(f"{path} is not JSON ({e})", hint="re-run the command that wrote it") from None
    if not isinstance(doc, dict):
        raise UsageError(f"{path} does not hold a JSON object", hint="re-run the command that wrote it")
    return doc


def _href(name: str) -> str:
    return quote(name, safe="/")


def _link(run_dir: Path, path) -> str | None:
    """The run-relative name of a file the run recorded (an absolute path from another machine is
    looked up by its name beside the report), or None when it is not in the folder."""
    if not path:
        return None
    name = Path(str(path)).name
    return name if name and (run_dir / name).is_file() else None


def _figure(out: list, notes: list, fid: str, caption: str, alt: str, draw) -> None:
    """Draw one figure into figures/<fid>.svg; a figure the data cannot support becomes a note."""
    try:
        path = draw(f"{fid}.svg")
    except (UsageError, ValueError, KeyError, TypeError, IndexError) as e:
        notes.append(f"figure {fid} not drawn: {e}")
        return
    if path is not None:
        out.append({"id": fid, "src": _href(f"{FIGURES}/{Path(path).name}"), "caption": caption, "alt": alt,
                    "path": Path(path)})


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8", newline="\n")
    return path


def _prediction(run_dir: Path, figs: list, notes: list, figdir: Path) -> None:
    src = run_dir / "prediction.json"
    if not src.is_file():
        return
    from .twin_plots import plot_prediction

    doc = _load_json(src)
    if doc.get("schema") not in (None, PREDICTION_SCHEMA):
        notes.append(f"prediction.json has schema {doc.get('schema')!r}, not {PREDICTION_SCHEMA}: not drawn")
        return
    times = list(doc.get("times") or [])
    marg = doc.get("selected") or doc.get("marginals") or {}
    if isinstance(marg, list):           # every step's marginal, indexed by t
        marg = {str(t): marg[t] for t in times if 0 <= t < len(marg)}

    def draw(name):
        rows = [marg[str(t)] for t in times]
        return fg.styled(plot_prediction)(rows, times, figdir / name)

    _figure(figs, notes, "prediction",
            "Predicted damage-state distributions p(D_t = [z1, z2]) of the digital twin at times "
            + ", ".join(str(t) for t in times) + ".",
            "heatmaps of the predicted damage-state distribution", draw)


def _files(run_dir: Path, entries, *, also=()) -> list[dict]:
    """Links to the run's files that exist (or that this rendering writes: ``also``)."""
    out, seen = [], set()
    for name, what in entries:
        if name and name not in seen and (name in also or (run_dir / name).is_file()):
            seen.add(name)
            out.append({"name": name, "href": _href(name), "what": what})
    return out


# --------------------------------------------------------------------------------------------
# verify runs

def _render_verify(run_dir: Path, *, html: bool, md: bool) -> list[Path]:
    report = _load_json(run_dir / "report.json")
    if report.get("schema") != SCHEMA:
        raise UsageError(f"{run_dir / 'report.json'} has schema {report.get('schema')!r}, not {SCHEMA}",
                         hint="re-run `twinguard verify` with this version to write a current report")
    written = []
    if html:
        written += _verify_html(run_dir, report, md=md)
    if md:
        written.append(_write(run_dir / "report.md", render_markdown(report)))
    return written


def _verify_figures(run_dir: Path, r: dict) -> tuple[list[dict], list[str]]:
    figdir = run_dir / FIGURES
    figs: list[dict] = []
    notes: list[str] = []
    scenario = r.get("scenario")
    pm = _link(run_dir, r.get("policy_map"))
    if pm and scenario:
        doc = _load_json(run_dir / pm)
        init = doc.get("initial") or {}
        where = ", ".join(f"{k}={v}" for k, v in init.items())
        _figure(figs, notes, "policy_map",
                f"Policy map of the {doc.get('objective', 'min_cost')} scheduler: the chosen action in every "
                f"decision state, at the initial damage levels (state {where}) and at higher damage levels. "
                + _map_legend(scenario),
                "policy map", lambda name: fg.policy_map(doc, scenario, figdir / name))
    items = []
    for name, e in (r.get("estimates") or {}).items():
        if not isinstance(e, dict):
            continue
        post = e.get("posterior")
        if not isinstance(post, dict):
            continue
        prior = e.get("prior") if isinstance(e.get("prior"), dict) else None
        items.append({"name": name, "prior": (prior["alpha"], prior["beta"]) if prior else None,
                      "posterior": (post["alpha"], post["beta"]), "alpha": e.get("alpha") or 0.25,
                      "estimator": e.get("estimator"), "estimate": e.get("value")})
    if items:
        alpha = ", ".join(sorted({f"{fg.num(it['alpha']):g}" for it in items}))
        _figure(figs, notes, "betas",
                f"Beta prior and posterior of each damage probability with the posterior's MAP, VaR and CVaR "
                f"(upper tail alpha = {alpha}) marked; the model is instantiated with the estimate.",
                "Beta distributions with risk measures", lambda name: fg.betas(items, figdir / name))
    c = r.get("constrained")
    if isinstance(c, dict) and c.get("pareto"):
        marks = {k: c[k] for k in ("optimal", "deterministic", "safest") if isinstance(c.get(k), dict)}
        _figure(figs, notes, "pareto",
                "Pareto front of expected cost against P[!crash U goal] (Storm's multi-objective vertices), "
                "with the threshold and the chosen schedulers.",
                "Pareto front cost vs safety",
                lambda name: fg.pareto(c["pareto"], figdir / name, threshold=c.get("threshold", r.get("threshold")),
                                       marks=marks))
    _prediction(run_dir, figs, notes, figdir)
    return figs, notes


def _map_legend(scenario: dict) -> str:
    if scenario.get("model") == "collision_avoidance":
        return ("Own altitude band against the time to encounter, one panel per intruder band (dashed); "
                "colour is the manoeuvre, arrows the band change; blank cells are states the model never reaches.")
    return ("Arrows give the direction, colour the manoeuvre; no-fly cells are hatched, targets numbered "
            "in delivery order (the next one in gold), the start is the green square; blank cells hold no decision.")


def _scenario_rows(s: dict | None) -> list[tuple[str, str]]:
    if not isinstance(s, dict):
        return []
    ctx = s.get("context") or {}
    cells = lambda cs: " ".join(f"({c[0]}, {c[1]})" for c in cs) if cs else "none"
    rows = []
    if "width" in ctx:
        rows += [("grid", f"{ctx.get('width')} x {ctx.get('height')}, start {cells([ctx['start']]) if ctx.get('start') else ''}"),
                 ("targets (in order)", cells(ctx.get("targets"))),
                 ("no-fly cells", cells(ctx.get("no_fly")))]
    if "bands" in ctx:
        rows += [("altitude bands", str(ctx.get("bands"))),
                 ("own / intruder initial band", f"{ctx.get('own_initial')} / {ctx.get('intruder_initial')}"),
                 ("time to encounter", str(ctx.get("horizon")))]
    d = s.get("damage") or {}
    if d:
        rows.append(("damage: initial levels, failure level", f"{d.get('initial')}, {d.get('failure_level')}"))
    for m in s.get("manoeuvres") or ():
        rows.append((f"manoeuvre {m.get('name')}", f"damage parameter {m.get('parameter')}, cost {m.get('cost')}"))
    return rows


def _verify_html(run_dir: Path, r: dict, *, md: bool) -> list[Path]:
    for key, default in (("estimates", {}), ("results", None), ("properties", []), ("constrained", None),
                         ("certificate", None), ("scheduler", None), ("scenario", None), ("timings", {}),
                         ("versions", {}), ("from_state", None), ("mode", ""), ("precision", ""),
                         ("threshold", ""), ("created", ""), ("verdict", ""), ("verdict_line", "")):
        r.setdefault(key, default)
    figs, notes = _verify_figures(run_dir, r)
    measures = {}
    for name, e in (r.get("estimates") or {}).items():
        post = e.get("posterior") if isinstance(e, dict) else None
        if isinstance(post, dict):
            try:
                measures[name] = fg.risk_measures((post["alpha"], post["beta"]), fg.num(e.get("alpha") or 0.25))
            except (UsageError, KeyError, TypeError, ValueError):
                pass
    model = r.get("model") or {}
    links, links_text = {"report.json": "report.json"}, {}
    prism = _link(run_dir, model.get("prism"))
    if prism:
        links["prism"], links_text["prism"] = _href(prism), prism
    sched = _link(run_dir, (r.get("scheduler") or {}).get("path"))
    if sched:
        links["scheduler"], links_text["scheduler"] = _href(sched), sched
    entries = [("report.json", "the report as data (twinguard.safety-report/1)"),
               ("report.md", "the report as Markdown"), (prism, "the PRISM model that was checked"),
               (Path(prism).with_suffix(".props").name if prism else None, "its properties")]
    entries.append((sched, "the exported scheduler"))
    c = r.get("constrained") if isinstance(r.get("constrained"), dict) else {}
    for key in ("optimal", "deterministic", "safest"):
        s = (c.get(key) or {}).get("scheduler") if isinstance(c.get(key), dict) else None
        if isinstance(s, dict):
            entries.append((_link(run_dir, s.get("path")), f"the {key} scheduler"))
    entries.append((_link(run_dir, r.get("policy_map")), "the policy map as data"))
    entries.append(("prediction.json", "the twin's predicted damage distributions"))
    entries.append(("scheduler_min_cost.json", "the min-cost scheduler"))
    files = _files(run_dir, entries, also=("report.md",) if md else ())
    files += [{"name": f"{FIGURES}/{f['path'].name}", "href": f["src"], "what": "figure"} for f in figs]
    page = _env(True).get_template("report.html.j2").render(
        r=r, tone=TONES.get(str(r.get("verdict")), "unsure"), figures=figs, notes=notes, measures=measures,
        result_rows=RESULT_ROWS, scenario_rows=_scenario_rows(r.get("scenario")), links=links,
        links_text=links_text, files=files)
    return [f["path"] for f in figs] + [_write(run_dir / "report.html", page)]


# --------------------------------------------------------------------------------------------
# monitor runs

def read_mission_log(path: Path) -> tuple[dict, list[dict], dict | None, list[str]]:
    """(header, steps, summary or None, notes) of a mission log, read only: a last line cut short by
    a kill is skipped (and noted), never removed from the file."""
    from .monitor import read_log, strip_internal

    header, steps, summary, notes = read_log(path, repair=False)
    return (strip_internal(header), [strip_internal(r) for r in steps],
            strip_internal(summary) if summary else None, notes)


def _bounds_text(b) -> str:
    v, lo, hi = fg._bounds(b)
    if math.isnan(v):
        return ""
    if lo == hi == v or math.isnan(lo) or math.isnan(hi):
        return _num(v)
    return f"{_num(v)} [{_num(lo)}, {_num(hi)}]"


def _state_text(state) -> str:
    if not isinstance(state, dict):
        return ""
    return " ".join(f"{k}={v}" for k, v in state.items())


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def mission_verdict(header: dict, steps: list[dict], summary: dict | None) -> tuple[str, str]:
    """(verdict line, tone): the outcome first, then whether the plan held at every planned step
    (the alerts), with the threshold."""
    settings = header.get("settings") or {}
    thr = settings.get("threshold")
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
    def met(step) -> bool:      # the flown policy's certified safety (lower bound) reaches the threshold
        low = ((step["plan"].get("safety") or {}).get("lower"))
        return isinstance(low, (int, float)) and isinstance(thr, (int, float)) and low >= thr

    ok = sum(1 for s in planned if met(s))
    prop = f"P[!crash U goal] >= threshold {thr:g}" if isinstance(thr, (int, float)) else "P[!crash U goal] >= threshold"
    if alerts == 0:
        how = f"the min-cost plan met {prop} at every one of the {_plural(len(planned), 'planned step')} (0 alerts)"
    else:
        how = (f"the flown policy met {prop} at {ok} of {_plural(len(planned), 'planned step')}; "
               f"{_plural(alerts, 'alert')} (the min-cost plan was not flown there)")
    line = f"Mission outcome: {outcome.upper()} after {_plural(int(n), 'step')} -- {how}"
    if summary is None:
        line += "; the log has no summary (the mission did not finish)"
    tone = "bad" if outcome in ("crash", "incomplete") else "unsure" if alerts or outcome != "goal" else "good"
    return line, tone


def _mission_view(run_dir: Path, log: Path, header: dict, steps: list[dict], summary: dict | None) -> dict:
    settings = header.get("settings") or {}
    scen = header.get("scenario") or {}
    name = scen.get("name") or (header.get("scenario_context") or {}).get("name") or log.stem
    line, tone = mission_verdict(header, steps, summary)
    params = list(header.get("parameters") or [])
    for s in steps:
        for p in (s.get("estimates") or {}):
            if p not in params:
                params.append(p)
    rows = []
    if summary is not None:
        rows += [("outcome", summary.get("outcome")), ("steps", summary.get("steps")),
                 ("initial expected cost", _num(summary.get("initial_expected_cost"))),
                 ("actual cost", _num(summary.get("actual_cost"))),
                 ("cost reduction", f"{fg.num(summary.get('cost_reduction_percent')):.2f} %"),
                 ("alerts", summary.get("alerts")), ("final state", _state_text(summary.get("final_state")))]
    else:
        last = steps[-1] if steps else {}
        rows += [("outcome", "incomplete (no summary record)"), ("steps logged", len(steps)),
                 ("last status", last.get("status", "")), ("cost so far", _num(last.get("cumulative_cost"))),
                 ("last state", _state_text(last.get("state")))]
    rows.append(("threshold", settings.get("threshold", "")))
    priors = header.get("priors") or {}
    post_rows = []
    final_post = (summary or {}).get("posteriors") or {}
    if not final_post and steps:
        final_post = {k: dict(v) for k, v in (steps[-1].get("posteriors") or {}).items()}
    true_q = settings.get("true_q") or {}
    for p, d in final_post.items():
        if not isinstance(d, dict):
            continue
        pr = priors.get(p)
        post_rows.append({"name": p, "prior": _beta(pr) if isinstance(pr, dict) else "",
                          "posterior": _beta(d) if {"alpha", "beta"} <= set(d) else "",
                          "mean": d.get("mean"), "map": d.get("map"), "estimate": d.get("estimate"),
                          "true": d.get("true", true_q.get(p)), "error": d.get("error")})
    model = header.get("model") or {}
    model_rows = [("scenario", name), ("scenario file", scen.get("path", "")), ("scenario sha256", scen.get("sha256", "")),
                  ("states / transitions / choices",
                   f"{model.get('states', '')} / {model.get('transitions', '')} / {model.get('choices', '')}"),
                  ("variables", ", ".join(str(v) for v in header.get("variables") or ())),
                  ("parameters", ", ".join(str(v) for v in header.get("parameters") or ()))]
    model_rows += _scenario_rows(header.get("scenario_context"))
    alerts = [{"t": s.get("t"), "kind": (s["alert"] or {}).get("kind", ""), "message": (s["alert"] or {}).get("message", ""),
               "state": _state_text(s.get("state")), "policy": (s.get("decision") or {}).get("policy", "")}
              for s in steps if isinstance(s.get("alert"), dict)]
    step_rows = []
    for s in steps:
        plan = s.get("plan") if isinstance(s.get("plan"), dict) else {}
        dec = s.get("decision") if isinstance(s.get("decision"), dict) else {}
        step_rows.append({"t": s.get("t"), "state": _state_text(s.get("state")), "status": s.get("status", ""),
                          "action": dec.get("action") or "", "policy": dec.get("policy") or "",
                          "cumulative": s.get("cumulative_cost"), "safety": _bounds_text(plan.get("safety")),
                          "cost_to_go": _bounds_text(plan.get("expected_cost_to_go")),
                          "estimates": s.get("estimates") or {},
                          "alert": (s.get("alert") or {}).get("kind", "") if isinstance(s.get("alert"), dict) else ""})
    stages: dict[str, list[float]] = {}
    for s in steps:
        for k, v in (s.get("timings") or {}).items():
            x = fg.num(v)
            if math.isfinite(x):
                stages.setdefault(k, []).append(x)
    timings = [{"stage": k, "median": statistics.median(v), "total": math.fsum(v), "n": len(v)}
               for k, v in stages.items()]
    return {"name": name, "created": header.get("created", ""), "verdict_line": line, "tone": tone,
            "settings": settings, "summary_rows": rows, "posterior_rows": post_rows, "model_rows": model_rows,
            "alerts": alerts, "step_rows": step_rows, "param_names": params, "timings": timings,
            "versions": header.get("versions") or {}, "log_name": log.name, "log_href": _href(log.name)}


def _mission_figures(run_dir: Path, header: dict, steps: list[dict], summary: dict | None):
    figdir = run_dir / FIGURES
    figs: list[dict] = []
    notes: list[str] = []
    settings = header.get("settings") or {}
    scenario = header.get("scenario_context")
    thr = settings.get("threshold")
    _figure(figs, notes, "mission_cost",
            "Expected cost-to-go of the flown policy (sound bounds shaded) and the actual cumulative cost per step; "
            "alert steps are shaded red.", "mission cost per step",
            lambda name: fg.mission_cost(steps, figdir / name,
                                         initial_expected=(summary or {}).get("initial_expected_cost")))
    _figure(figs, notes, "mission_safety",
            "P[!crash U goal] of the flown policy at every planned step with its sound bounds, the best "
            "achievable safety and the threshold.", "safety per step",
            lambda name: fg.mission_safety(steps, figdir / name, threshold=thr))
    _figure(figs, notes, "mission_actions",
            "The action taken at every step: direction (or manoeuvre) and its manoeuvre colour; outlined "
            "markers where another policy than the min-cost one was flown.", "actions per step",
            lambda name: fg.mission_actions(steps, scenario, figdir / name))
    priors = header.get("priors") or {}
    final = (summary or {}).get("posteriors") or (steps[-1].get("posteriors") if steps else {}) or {}
    last_est = (steps[-1].get("estimates") if steps else {}) or {}
    true_q = settings.get("true_q") or {}
    items = []
    for p, d in final.items():
        if not isinstance(d, dict) or not {"alpha", "beta"} <= set(d):
            continue
        pr = priors.get(p)
        items.append({"name": p, "prior": (pr["alpha"], pr["beta"]) if isinstance(pr, dict) else None,
                      "posterior": (d["alpha"], d["beta"]), "alpha": settings.get("alpha") or 0.25,
                      "estimator": settings.get("estimator"), "estimate": d.get("estimate", last_est.get(p)),
                      "true": d.get("true", true_q.get(p))})
    if items:
        _figure(figs, notes, "betas",
                f"Beta prior and final posterior of each damage probability, with the posterior's MAP, VaR and "
                f"CVaR (alpha = {fg.num(settings.get('alpha') or 0.25):g}) and the true value marked.",
                "prior and posterior Beta distributions", lambda name: fg.betas(items, figdir / name))
    for fname, what in (("policy_t0.json", "at the start"), ("policy_final.json", "at the last planned step")):
        if not (run_dir / fname).is_file() or not scenario:
            continue
        doc = _load_json(run_dir / fname)
        init = doc.get("initial") or {}
        fid = Path(fname).stem
        _figure(figs, notes, fid,
                f"Policy map {what} ({doc.get('objective', '')}; state "
                f"{', '.join(f'{k}={v}' for k, v in init.items())}) at the damage levels of that time and "
                f"higher ones. " + _map_legend(scenario), f"policy map {what}",
                lambda name, doc=doc: fg.policy_map(doc, scenario, figdir / name))
    sensors = run_dir / "sensors.json"
    if sensors.is_file():
        from types import SimpleNamespace

        from .twin_plots import plot_confusion

        doc = _load_json(sensors)

        def draw_confusion(name):
            counts = np.asarray(doc["counts"], dtype=float)
            conf = SimpleNamespace(matrix=counts / counts.sum(axis=1, keepdims=True), levels=int(doc["levels"]),
                                   **{k: float(doc[k]) for k in ("accuracy", "accuracy_z1", "accuracy_z2")})
            return fg.styled(plot_confusion)(conf, figdir / name)

        _figure(figs, notes, "confusion",
                f"Confusion matrix of the strain-based state estimate ({doc.get('n_realisations')} noisy "
                f"realisations per state): accuracy {fg.num(doc.get('accuracy')):.4f}, z1 "
                f"{fg.num(doc.get('accuracy_z1')):.4f}, z2 {fg.num(doc.get('accuracy_z2')):.4f}.",
                "confusion matrix of the state estimate", draw_confusion)
    twin = [s for s in steps if isinstance(s.get("twin"), dict)]
    if twin:
        from .twin_plots import plot_state_evolution

        def draw(name):
            times = [s["t"] for s in twin]
            truth = [[s["twin"]["truth"]["z1"], s["twin"]["truth"]["z2"]] for s in twin]
            est = [[s["twin"]["estimate"]["z1"], s["twin"]["estimate"]["z2"]] for s in twin]
            fm = [s["twin"].get("filtered_mean") for s in twin]
            fm = fm if all(isinstance(m, (list, tuple)) and len(m) == 2 for m in fm) else None
            return fg.styled(plot_state_evolution)(times, truth, est, fm, figdir / name)

        _figure(figs, notes, "state_evolution",
                "Damage state of the digital twin over the mission: z1 and z2, truth against the sensor-based "
                "estimate (and the filtered mean).", "state evolution z1, z2", draw)
    _prediction(run_dir, figs, notes, figdir)
    return figs, notes


def _render_mission(run_dir: Path, log: Path, *, html: bool, md: bool) -> list[Path]:
    header, steps, summary, notes = read_mission_log(log)
    figs, fig_notes = _mission_figures(run_dir, header, steps, summary) if (html or md) else ([], [])
    notes = notes + fig_notes
    m = _mission_view(run_dir, log, header, steps, summary)
    prism = f"{m['name']}.prism" if m["name"] else None
    files = _files(run_dir, [(log.name, "the mission log (twinguard.mission-log/1)"),
                             ("report.md", "the report as Markdown"),
                             (prism, "the PRISM model"), (f"{m['name']}.props", "its properties"),
                             ("policy_t0.json", "the policy map at the start, as data"),
                             ("policy_final.json", "the policy map at the last planned step, as data"),
                             ("prediction.json", "the twin's predicted damage distributions"),
                             ("sensors.json", "the strain sensors' confusion matrix and accuracy")],
                   also=("report.md",) if md else ())
    files += [{"name": f"{FIGURES}/{f['path'].name}", "href": f["src"], "what": "figure"} for f in figs]
    written = [f["path"] for f in figs]
    if html:
        page = _env(True).get_template("mission.html.j2").render(m=m, figures=figs, notes=notes, files=files)
        written.append(_write(run_dir / "report.html", page))
    if md:
        text = _env(False).get_template("mission.md.j2").render(m=m, figures=figs, notes=notes)
        written.append(_write(run_dir / "report.md", text))
    return written
