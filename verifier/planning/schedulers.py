"""Schedulers as JSON documents: a memoryless deterministic scheduler read from its induced chain
(``twinguard.scheduler/1``: every state it reaches, its valuation and action), a memoryless
randomised policy ({action: probability} per reachable state), and the policy map
(``twinguard.policy-map/1``: the action in *every* decision state of the MDP, what a figure draws;
for a randomised policy its most probable action, and the distributions where it mixes)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
from scipy.sparse.csgraph import breadth_first_order

from twinguard.verifier import storm
from twinguard.verifier.core import contract, schemas
from twinguard.verifier.core.files import write_text

from ._policy import Policy, PolicyModel


def _rows(table: np.ndarray, variables: list[str], booleans: set[str]) -> list[list]:
    """State-table rows as JSON values (booleans as true/false)."""
    flags = [v in booleans for v in variables]
    return [[bool(x) if f else int(x) for x, f in zip(row, flags)] for row in table.tolist()]


def _write(path: Path, doc: dict) -> None:
    """Compact JSON, one line: atomically, never through a symbolic link."""
    write_text(path, json.dumps(doc, separators=(",", ":")) + "\n")


def summary(rows: list[list], initial_row: list | None) -> dict:
    counts = Counter(r[-1] for r in rows)
    return {
        "reachable_states": len(rows),
        "actions": dict(sorted(counts.items(), key=lambda kv: (-kv[1], str(kv[0])))),
        "initial_action": initial_row[-1] if initial_row else None,
    }


def export(induced, program, variables: list[str], path: Path, *, objective: str) -> dict:
    """Write the JSON of the deterministic scheduler whose induced chain is ``induced``; return its
    summary (for the report)."""
    values = storm.state_values(induced, program, variables)
    arrays = storm.export_arrays(induced)
    rows = [
        row + [arrays.action_of(s)] for s, row in enumerate(_rows(values, variables, storm.boolean_variables(program)))
    ]
    init = storm.initial_state(induced, what="exporting a scheduler")
    _write(
        path,
        {
            "schema": schemas.SCHEDULER,
            "objective": objective,
            "kind": "memoryless deterministic",
            "variables": variables + ["action"],
            "initial_state": init,
            "states": rows,
        },
    )
    out = summary(rows, rows[init])
    out["initial_valuation"] = dict(zip(variables, rows[init][:-1]))
    return out


def export_policy(
    pm: PolicyModel, pol: Policy, original, program, variables: list[str], path: Path, objective: str
) -> dict:
    """Write a memoryless (possibly randomised) policy of the constrained solver: for each state it
    reaches, the state valuation and {action: probability}. ``original``: the caller's model, whose
    state valuations name the states (the solver's may be a renumbered part of it)."""
    P, _ = pm.policy_matrix(pol.probs)
    reach = np.sort(breadth_first_order(P, pm.init, directed=True, return_predecessors=False))
    table = storm.state_values(original, program, variables)
    if pm.to_original is not None:
        table = table[pm.to_original]
    values = _rows(table, variables, storm.boolean_variables(program))
    rows, randomised = [], 0
    for s in reach:
        lo, hi = pm.groups[s], pm.groups[s + 1]
        dist = {
            (pm.arrays.action_of(c) or f"choice{c - lo}"): float(pol.probs[c])
            for c in range(lo, hi)
            if pol.probs[c] > 0
        }
        if not dist:  # a policy has a distribution at every state (PolicyModel.of_occupation)
            raise ValueError(f"the {objective} policy has no choice at state {values[s]}")
        randomised += len(dist) > 1
        rows.append(values[s] + [dist])
    kind = "memoryless deterministic" if pol.deterministic else "memoryless randomised"
    _write(
        path,
        {
            "schema": schemas.SCHEDULER,
            "objective": objective,
            "kind": kind,
            "variables": variables + ["action"],
            "initial_state": int(np.searchsorted(reach, pm.init)),
            "states": rows,
            "source": pol.source,
        },
    )
    return {
        "path": str(path),
        "objective": objective,
        "kind": kind,
        "reachable_states": len(rows),
        "randomised_states": randomised,
        "source": pol.source,
    }


def export_policy_map(mdp, sched, built, path: Path, *, objective: str, damage: dict | None = None) -> dict:
    """The Storm scheduler's action in every decision state of the MDP (not only those it reaches).
    Rows: the variable values (``built.variables`` order), then the action."""
    arrays = storm.export_arrays(mdp)
    rows = arrays.groups[:-1] + storm.scheduler_choices(sched, mdp.nr_states)
    actions = [arrays.action_of(c) for c in rows.tolist()]
    table = storm.state_values(mdp, built.program, built.variables)
    return _write_map(
        actions, table, built.variables, storm.initial_state(mdp, what="a policy map"), path, objective, damage
    )


def export_policy_rows(
    rows: np.ndarray,
    action_names: list[str],
    built,
    initial: int,
    path: Path,
    *,
    objective: str,
    only: np.ndarray | None = None,
) -> dict:
    """The same map for a policy given as a global row per state (the engine's), numbered like the
    parametric model whose rows ``action_names`` names; ``only`` (bool per state): the states it
    was planned for (the engine plans the states ahead of the current one), the others left out."""
    actions = [action_names[int(c)] if only is None or only[s] else None for s, c in enumerate(rows)]
    return _write_map(actions, built.state_table(), built.variables, initial, path, objective, None)


def export_policy_map_of(pm: PolicyModel, pol: Policy, original, built, path: Path, *, objective: str) -> dict:
    """The map of a (possibly randomised) policy of the constrained solver, in every decision state
    of its model: each row carries the policy's most probable action, and ``mixed`` lists the rows
    where it randomises, with the whole distribution ({action: probability})."""
    table = storm.state_values(original, built.program, built.variables)
    if pm.to_original is not None:
        table = table[pm.to_original]
    actions, mixed = [], {}
    for s in range(pm.S):
        lo, hi = pm.groups[s], pm.groups[s + 1]
        probs = pol.probs[lo:hi]
        names = [pm.arrays.action_of(c) for c in range(lo, hi)]
        actions.append(names[int(np.argmax(probs))] if hi > lo else None)
        if np.count_nonzero(probs > 0) > 1:
            mixed[s] = {(n or f"choice{k}"): float(q) for k, (n, q) in enumerate(zip(names, probs)) if q > 0}
    info = _write_map(actions, table, built.variables, pm.init, path, objective, None, mixed=mixed)
    info["randomised_states"] = len(mixed)
    return info


def _write_map(
    actions: list,
    table: np.ndarray,
    variables: list[str],
    initial: int,
    path: Path,
    objective: str,
    damage: dict | None,
    mixed: dict[int, dict] | None = None,
) -> dict:
    keep = [
        s
        for s, a in enumerate(actions)
        if a is not None and a not in contract.NOT_DECISIONS and not a.startswith("choice")
    ]
    out = [[int(v) for v in table[s]] + [actions[s]] for s in keep]
    doc = {
        "schema": schemas.POLICY_MAP,
        "objective": objective,
        "variables": list(variables) + ["action"],
        "initial": dict(zip(variables, (int(v) for v in table[initial]))),
        "damage": damage,
        "states": out,
    }
    if mixed is not None:  # a randomised policy: row index -> its distribution where it mixes
        doc["kind"] = "memoryless randomised" if mixed else "memoryless deterministic"
        doc["mixed"] = [[row, mixed[s]] for row, s in enumerate(keep) if s in mixed]
    _write(path, doc)
    return {"path": str(path), "objective": objective, "decision_states": len(out)}
