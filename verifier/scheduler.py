"""Export a memoryless deterministic scheduler as JSON: state valuation -> action name, for the
states reachable under it (read from its induced DTMC, which keeps valuations and choice labels)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

SCHEMA = "twinguard.scheduler/1"


def table(induced, program, variables: list[str]) -> tuple[list[str], list[list]]:
    """(variables, rows): one row per reachable state, its variable values then its action."""
    sv = induced.state_valuations
    em = program.expression_manager
    columns = []
    for v in variables:
        var = em.get_variable(v)
        columns.append([int(x) if not isinstance(x, bool) else x for x in sv.get_values_states(var)])
    cl = induced.choice_labeling if induced.has_choice_labeling() else None
    rows = []
    for s in range(induced.nr_states):
        labels = sorted(cl.get_labels_of_choice(s)) if cl is not None else []
        action = labels[0] if labels else None
        rows.append([col[s] for col in columns] + [action])
    return variables, rows


def summary(rows: list[list], initial_row: list | None) -> dict:
    counts = Counter(r[-1] for r in rows)
    return {"reachable_states": len(rows),
            "actions": dict(sorted(counts.items(), key=lambda kv: (-kv[1], str(kv[0])))),
            "initial_action": initial_row[-1] if initial_row else None}


def export(induced, program, variables: list[str], path: Path, *, objective: str) -> dict:
    """Write the scheduler JSON; return its summary (for the report)."""
    names, rows = table(induced, program, variables)
    init = induced.initial_states[0]
    doc = {"schema": SCHEMA, "objective": objective, "kind": "memoryless deterministic",
           "variables": names + ["action"], "initial_state": init, "states": rows}
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="utf-8") as f:
        json.dump(doc, f, separators=(",", ":"))
        f.write("\n")
    out = summary(rows, rows[init])
    out["initial_valuation"] = dict(zip(names, rows[init][:-1]))
    return out


MAP_SCHEMA = "twinguard.policy-map/1"
NOT_DECISIONS = ("wear", "stop")      # sub-steps and absorbing self-loops are not decisions


def export_policy_map(mdp, scheduler, built, path: Path, *, objective: str, damage: dict | None = None) -> dict:
    """The scheduler's action in *every* decision state of the MDP (not only those it reaches):
    what a policy map draws. Rows: the variable values (``built.variables`` order), then the action."""
    from . import explicit

    ex = explicit.export(mdp)
    table = built.state_table()
    rows = []
    for s in range(mdp.nr_states):
        c = int(ex.groups[s]) + scheduler.get_choice(s).get_deterministic_choice()
        action = ex.action_of(c)
        if action is None or action in NOT_DECISIONS:
            continue
        rows.append([int(v) for v in table[s]] + [action])
    doc = {"schema": MAP_SCHEMA, "objective": objective, "variables": list(built.variables) + ["action"],
           "initial": dict(zip(built.variables, (int(v) for v in table[mdp.initial_states[0]]))),
           "damage": damage, "states": rows}
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="utf-8") as f:
        json.dump(doc, f, separators=(",", ":"))
        f.write("\n")
    return {"path": str(path), "objective": objective, "decision_states": len(rows)}


def scenario_context(scenario) -> dict:
    """The plain-data part of a scenario that figures need (grid, targets, bands ...)."""
    ctx = scenario.spec.get("context", {})
    keep = ("width", "height", "start", "targets", "no_fly", "bands", "own_initial", "intruder_initial", "horizon")
    out = {k: ctx[k] for k in keep if k in ctx}
    return {"model": scenario.model, "name": scenario.name, "context": out,
            "damage": {"initial": list(scenario.damage.initial), "failure_level": scenario.damage.failure_level},
            "manoeuvres": [{"name": m.name, "parameter": m.parameter, "cost": m.cost} for m in scenario.manoeuvres]}
