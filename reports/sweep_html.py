"""The page of a ``twinguard sweep`` folder (sweep.json and each configuration's campaign folder):
each statistic against each swept value, with interval bars, and a table of the configurations."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np

from twinguard.verifier.core import schemas

from ._common import FIGURES, add_figure, files
from .campaign_html import checked_document, ci_text, mission_timings, written_page
from .figures import statistics as cf


def _groups(doc: dict, axis: int, stat) -> dict[str, list]:
    """For swept axis ``axis``: one series per combination of the other axes' values."""
    axes = doc["axes"]
    others = [a for i, a in enumerate(axes) if i != axis]
    by_values = {json.dumps(c["values"], sort_keys=True): c for c in doc["configurations"]}
    out = {}
    for combo in itertools.product(*(a["values"] for a in others)):
        name = ", ".join(f"{a['field']}={v}" for a, v in zip(others, combo))
        series = []
        for v in axes[axis]["values"]:
            values = dict(zip((a["field"] for a in others), combo))
            values[axes[axis]["field"]] = v
            c = by_values.get(json.dumps(values, sort_keys=True))
            series.append(None if c is None else stat(c))
        out[name] = series
    return out


def render_sweep(folder: Path, *, html: bool = True, md: bool = True) -> list[Path]:
    """report.html of a sweep folder: each statistic against each swept value, with CI bars."""
    doc = checked_document(folder / "sweep.json", schemas.SWEEP)
    figs: list[dict] = []
    notes: list[str] = []
    out = folder / FIGURES
    st = lambda key: lambda c: c["statistics"][key]
    for i, axis in enumerate(doc["axes"]):
        field, values = axis["field"], axis["values"]
        slug = "".join(ch if ch.isalnum() else "-" for ch in field)
        for key, what in (
            ("cost_reduction_percent", "total expected cost"),
            ("manoeuvre_cost_reduction_percent", "manoeuvre cost only"),
        ):
            add_figure(
                figs,
                notes,
                f"sweep-{slug}-{key}",
                f"Mean cost reduction ({what}) against {field}, 95 % t-interval bars.",
                f"cost reduction against {field}",
                lambda n, key=key, what=what, i=i, field=field, values=values: cf.against(
                    field, values, _groups(doc, i, st(key)), out / n, ylabel=f"cost reduction, {what} (%)"
                ),
            )
        bound = _groups(
            doc,
            i,
            lambda c: (
                None
                if c["statistics"]["settings"].get("threshold") is None
                else 1 - c["statistics"]["settings"]["threshold"]
            ),
        )
        for key in ("goal_rate", "crash_rate"):
            add_figure(
                figs,
                notes,
                f"sweep-{slug}-{key}",
                f"{key.replace('_', ' ')} against {field}, 95 % Wilson intervals"
                + ("; dashed: 1 - p, the crash rate the threshold p allows." if key == "crash_rate" else "."),
                f"{key} against {field}",
                lambda n, key=key, i=i, field=field, values=values, bound=bound: cf.against(
                    field,
                    values,
                    _groups(doc, i, st(key)),
                    out / n,
                    ylabel=f"{key.replace('_', ' ')} (%)",
                    scale=100,
                    bounds=bound if key == "crash_rate" else None,
                    bound_label="1 - p",
                ),
            )
        for p in _parameters(doc):
            add_figure(
                figs,
                notes,
                f"sweep-{slug}-error-{p}",
                f"Mean |posterior mean - true| of {p} at the end of the missions against {field}.",
                f"posterior error against {field}",
                lambda n, p=p, i=i, field=field, values=values: cf.against(
                    field,
                    values,
                    _groups(doc, i, lambda c: c["statistics"]["posterior_error"][p]["absolute"]),
                    out / n,
                    ylabel=f"|error| of {p}",
                ),
            )
        add_figure(
            figs,
            notes,
            f"sweep-{slug}-step-time",
            f"Wall-clock seconds per mission step against {field} (mean over missions, normal 95 % interval; "
            f"timings.json of each configuration).",
            f"time per step against {field}",
            lambda n, i=i, field=field, values=values: cf.against(
                field,
                values,
                _groups(doc, i, lambda c: _step_time(folder / c["folder"])),
                out / n,
                ylabel="seconds per step",
            ),
        )
    rows = []
    for c in doc["configurations"]:
        s = c["statistics"]
        med = s.get("median_cost_reduction_percent") or {}
        rows.append(
            [
                ", ".join(f"{k}={v}" for k, v in c["values"].items()),
                " ".join(ci_text(s["cost_reduction_percent"])),
                " ".join(ci_text(s["manoeuvre_cost_reduction_percent"])),
                "" if med.get("total") is None else f"{med['total']:.2f}",
                " ".join(ci_text(s["goal_rate"], "{:.1f}", 100)),
                " ".join(ci_text(s["crash_rate"], "{:.1f}", 100)),
                s["runs_with_alerts"],
                c["exit_code"],
            ]
        )
    table = {
        "id": "configurations",
        "title": f"Configurations ({len(rows)})",
        "text_columns": 1,
        "compact": True,
        "header": [
            "values",
            "reduction % [95 % CI]",
            "manoeuvre-only % [95 % CI]",
            "median reduction %",
            "goal %",
            "crash %",
            "missions with alerts",
            "exit code",
        ],
        "rows": rows,
        "note": "Each configuration is a campaign folder of its own (its report: twinguard report FOLDER).",
    }
    page = {
        "kind": "sweep",
        "name": f"{doc['scenario']}: " + " x ".join(f"{a['field']} ({len(a['values'])})" for a in doc["axes"]),
        "headline": f"{len(rows)} configurations x {doc['runs']} missions (seeds {doc['seeds'][0]}..{doc['seeds'][1]})",
        "tone": "unsure" if any(c["exit_code"] for c in doc["configurations"]) else "good",
        "source": "sweep.json",
        "tables": [table],
    }
    listed = files(folder, [("sweep.json", f"the grid and each configuration's statistics ({schemas.SWEEP})")])
    listed += [
        {"name": f"{c['folder']}/", "href": f"{c['folder']}/", "what": "campaign folder"} for c in doc["configurations"]
    ]
    return written_page(folder, page, figs, notes, listed, html=html)


def _parameters(doc: dict) -> list[str]:
    for c in doc["configurations"]:
        return list(c["statistics"]["posterior_error"])
    return []


def _step_time(folder: Path) -> dict:
    return _mean_ci([t.get("seconds_per_step") for t in mission_timings(folder).values()])


def _mean_ci(xs) -> dict:
    a = np.array([x for x in xs if x is not None], dtype=float)
    if len(a) == 0:
        return {"mean": None, "ci95": None}
    if len(a) == 1:
        return {"mean": float(a[0]), "ci95": None}
    h = 1.959963984540054 * float(a.std(ddof=1)) / math.sqrt(len(a))
    return {"mean": float(a.mean()), "ci95": [float(a.mean()) - h, float(a.mean()) + h]}
