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
