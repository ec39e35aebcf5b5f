"""Values read back from a run's stored JSON, for the figures and the pages alike: numbers that
may be missing or written as "inf"/"nan", sound bounds, and what each action of the model does."""

from __future__ import annotations

import math

from twinguard.verifier.core import contract


def num(v) -> float:
    """A JSON number (or "inf"/"nan"/None as written by the report) as a float; nan when missing."""
    if v is None or isinstance(v, bool):
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def bounds(b) -> tuple[float, float, float]:
    """(value, lower, upper) of a stored bounds object; nan for whatever is missing."""
    if not isinstance(b, dict):
        return math.nan, math.nan, math.nan
    return num(b.get("value")), num(b.get("lower")), num(b.get("upper"))


def action_table(scenario: dict | None) -> dict[str, dict]:
    """Every decision action of the run's model -> ``{"manoeuvre", "parameter", "direction",
    "move"}`` (:func:`twinguard.verifier.core.contract.action_table`). Runs store the table with their scenario
    context; for a run written before it did, the table is rebuilt from the manoeuvres (a band
    change the context does not record counts as 0)."""
    scenario = scenario or {}
    stored = scenario.get("actions")
    if isinstance(stored, dict):
        return stored
    manoeuvres = [(m.get("name"), m.get("parameter"), m.get("move", 0)) for m in scenario.get("manoeuvres") or ()]
    return contract.action_table(str(scenario.get("model", "")), manoeuvres)


def manoeuvre_of(action, actions: dict[str, dict]) -> str:
    """The manoeuvre an action flies; an action the table does not know stands for itself."""
    effect = actions.get(str(action))
    return str(effect["manoeuvre"]) if isinstance(effect, dict) else str(action)


def direction_of(action, actions: dict[str, dict]) -> str | None:
    """The UAV heading of an action (a key of ``contract.DIRECTIONS``), None for any other action."""
    effect = actions.get(str(action))
    d = effect.get("direction") if isinstance(effect, dict) else None
    return d if d in contract.DIRECTIONS else None
