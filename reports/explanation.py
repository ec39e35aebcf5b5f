"""The "Explanation" section of the verify and mission pages: every explanation file a run folder
holds (``explanation.json`` of verify or ``twinguard explain``, ``explanation-tN.json`` of
``twinguard explain --step N``), as tables of crash paths and critical states, the witness of a
violated verdict, and the critical states' heat map on the grid (UAV delivery)."""

from __future__ import annotations

import re
from pathlib import Path

from twinguard.verifier.core import contract, schemas
from twinguard.verifier.core.errors import UsageError

from . import figures as fg
from ._common import FIGURES, add_figure, href, load_json
from ._templates import bounds_text, num_text, state_text
from ._values import bounds, num

_STEP_FILE = re.compile(r"explanation-t(\d+)\.json")


def explanation_files(run_dir: Path) -> list[Path]:
    """explanation.json, then explanation-tN.json by step."""
    steps = sorted(
        (int(m.group(1)), p) for p in run_dir.glob("explanation-t*.json") if (m := _STEP_FILE.fullmatch(p.name))
    )
    first = [run_dir / "explanation.json"] if (run_dir / "explanation.json").is_file() else []
    return first + [p for _, p in steps]


def _actions(steps: list) -> str:
    """The decisions of a path, repeats counted ("gentle_east x3, aggressive_north"); the steps that
    are no decision (a damage sub-step) left out."""
    names = [
        str(s.get("action")) for s in steps if isinstance(s, dict) and s.get("action") not in contract.NOT_DECISIONS
    ]
    out: list[list] = []
    for n in names:
        if out and out[-1][0] == n:
            out[-1][1] += 1
        else:
            out.append([n, 1])
    return ", ".join(n if c == 1 else f"{n} x{c}" for n, c in out)


def _share(b) -> str:
    v, lo, hi = bounds(b)
    if v != v:  # nan: no share (no crash probability)
        return ""
    return f"{100 * v:.4g} % [{100 * lo:.4g}, {100 * hi:.4g}]"


def _percent(x) -> str:
    v = num(x)
    return "" if v != v else f"{100 * v:.3g} %"


def _sci(b) -> str:
    v, lo, hi = bounds(b)
    if v != v:
        return ""
    return f"{v:.4g}" if lo == hi == v else f"{v:.4g} [{lo:.4g}, {hi:.4g}]"


def _view(path: Path, doc: dict) -> dict:
    subject = doc.get("subject") or {}
    sched = subject.get("scheduler") or {}
    step = subject.get("step")
    critical = doc.get("critical_states") or {}
    witness = doc.get("witness") if isinstance(doc.get("witness"), dict) else None
    coverage = doc.get("coverage") or {}
    return {
        "file": path.name,
        "href": href(path.name),
        "title": f"step t = {step}" if step is not None else "the verdict's scheduler",
        "scheduler": f"{sched.get('objective') or ''} scheduler" + (f" ({sched['file']})" if sched.get("file") else ""),
        "source": sched.get("source", ""),
        "start": state_text(subject.get("from_state")),
        "estimates": ", ".join(f"{k}={num_text(v)}" for k, v in (subject.get("estimates") or {}).items()),
        "safety": bounds_text(doc.get("safety")),
        "verdict": str(doc.get("verdict", "")),
        "threshold": doc.get("threshold"),
        "crash": bounds_text(doc.get("crash_probability")),
        "chain_states": (doc.get("chain") or {}).get("states"),
        "k": doc.get("k"),
        "paths": [
            {
                "rank": i + 1,
                "probability": _sci(p.get("probability")),
                "length": len(p.get("steps") or ()),
                "actions": _actions(p.get("steps") or []),
                "end": state_text(p.get("end")),
            }
            for i, p in enumerate(doc.get("paths") or [])
        ],
        "covered": _share(coverage.get("share")),
        "covered_probability": _sci(coverage.get("probability")),
        "critical": [
            {
                "state": state_text(c.get("state")),
                "mass": _sci(c.get("mass")),
                "share": _percent(c.get("share")),
                "visits": _sci(c.get("visits")),
                "crash_step": f"{num(c.get('crash_step')):.4g}",
            }
            for c in critical.get("listed") or []
        ],
        "critical_states": critical.get("states"),
        "critical_total": _sci(critical.get("total")),
        "critical_note": critical.get("note") if not critical.get("certified", False) else None,
        "witness": None
        if witness is None
        else {
            "scope": witness.get("scope"),
            "claim": witness.get("claim", ""),
            "confirmed": bool(witness.get("confirmed")),
            "size": witness.get("size"),
            "of_states": witness.get("of_states"),
            "safety": bounds_text(witness.get("safety")),
        },
        "witness_note": doc.get("witness_note"),
        "figure": None,
    }


def explanation_section(
    run_dir: Path, scenario: dict | None, *, draw: bool
) -> tuple[list[dict], list[dict], list[str]]:
    """(one view per explanation file, the heat maps drawn, notes): a file that is not an
    explanation becomes a note; ``draw``: draw the heat maps (HTML pages)."""
    views, figs, notes = [], [], []
    for path in explanation_files(run_dir):
        try:
            doc = load_json(path)
        except UsageError as e:  # a broken file becomes a note, never a failed page
            notes.append(f"{path.name} not shown: {e.message}")
            continue
        if doc.get("schema") != schemas.EXPLANATION:
            notes.append(f"{path.name} has schema {doc.get('schema')!r}, not {schemas.EXPLANATION}: not shown")
            continue
        try:
            view = _view(path, doc)
        except (AttributeError, KeyError, TypeError, ValueError) as e:
            notes.append(f"{path.name} not shown: a field has the wrong shape ({type(e).__name__}: {e})")
            continue
        table = (doc.get("critical_states") or {}).get("table")
        if draw and table and scenario and scenario.get("model") == contract.UAV:
            fid = f"critical_{path.stem.replace('-', '_')}"
            drawn: list[dict] = []
            add_figure(
                drawn,
                notes,
                fid,
                f"Critical states of the {view['scheduler']} ({view['title']}): where the crash probability "
                f"{view['crash']} comes from -- each state's expected visits times the probability that its next "
                "step enters a crash state, summed by grid cell (left) and by the panels' damage levels (right).",
                "heat map of the crash mass by grid cell and by damage levels",
                lambda name, table=table: fg.critical_map(table, scenario, run_dir / FIGURES / name),
            )
            if drawn:
                view["figure"] = drawn[0]
                figs += drawn
        views.append(view)
    return views, figs, notes
