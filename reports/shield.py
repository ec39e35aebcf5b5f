"""The Shield part of a mission report (``monitor --pilot``): who flew, what the shield blocked and
where the guarantee fell, from the steps' ``shield`` records, with the budget and map figures."""

from __future__ import annotations

from pathlib import Path

from . import figures as fg
from ._common import add_figure
from ._templates import num_text, plural, state_text
from ._values import num


def _shielded(steps: list[dict]) -> list[dict]:
    return [s for s in steps if isinstance(s.get("shield"), dict)]


def shield_view(header: dict, steps: list[dict]) -> dict | None:
    """The section's rows and the blocked proposals; None for a mission flown without a pilot."""
    shielded = _shielded(steps)
    if not shielded:
        return None
    decided = [s for s in shielded if s.get("decision")]
    by: dict[str, int] = {}
    for s in decided:
        who = str(s["shield"].get("by"))
        by[who] = by.get(who, 0) + 1
    proposed = [s for s in decided if s["shield"].get("proposed") is not None]
    blocked = [s for s in decided if s["shield"].get("blocked")]
    fell = [
        s
        for s in shielded
        if num(s["shield"].get("shortfall")) > 0 or num((s["shield"].get("deviation") or {}).get("shortfall")) > 0
    ]
    last = shielded[-1]["shield"]
    settings = header.get("settings") or {}
    rows = [
        ("pilot", settings.get("pilot", "")),
        ("proposals", f"{len(proposed)} of {plural(len(decided), 'decision')}"),
        ("blocked", f"{len(blocked)} (the planner's or the safest action flown instead)"),
        ("flown by", ", ".join(f"{k} {n}" for k, n in sorted(by.items(), key=lambda kv: -kv[1]))),
        ("budget at the start (the threshold p)", num_text(shielded[0]["shield"].get("budget"))),
        ("budget at the end", num_text(last.get("budget"))),
        (
            "the guarantee fell",
            "never" if not fell else ", ".join(f"t = {s['t']}" for s in fell) + " (see the alerts)",
        ),
    ]
    return {
        "rows": rows,
        "blocked": [
            {
                "t": s.get("t"),
                "state": state_text(s.get("state")),
                "proposed": s["shield"].get("proposed"),
                "budget": num_text(s["shield"].get("budget")),
                "allowed": ", ".join(s["shield"].get("allowed") or ()) or "none",
                "flown": s["shield"].get("flown"),
                "by": s["shield"].get("by"),
                "q_lower": num_text(s["shield"].get("q_lower")),
            }
            for s in blocked
        ],
    }


def shield_figures(figs: list, notes: list, figdir: Path, header: dict, steps: list[dict]) -> None:
    """The budget over time and, for the UAV model, the blocked proposals on the grid."""
    if not _shielded(steps):
        return
    thr = (header.get("settings") or {}).get("threshold")
    add_figure(
        figs,
        notes,
        "shield_budget",
        "The shield's budget carried into every step -- what the mission still guarantees from there -- "
        "against L(s), the certified lower bound of the best safety at the state, and Q_L of the flown "
        "action; crosses mark blocked proposals, red bands the steps where the guarantee fell.",
        "shield budget per step",
        lambda name: fg.shield_budget(steps, figdir / name, threshold=thr),
    )
    add_figure(
        figs,
        notes,
        "shield_map",
        "The flown track (start: green square, targets numbered, no-fly cells hatched) and every "
        "proposal the shield blocked, as a red arrow from the cell where it was made.",
        "blocked proposals on the mission map",
        lambda name: fg.shield_map(steps, header.get("scenario_context"), figdir / name),
    )
