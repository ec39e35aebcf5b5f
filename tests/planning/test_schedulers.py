"""Schedulers as JSON documents (twinguard.verifier.planning.schedulers): the deterministic scheduler read from
its induced chain, and the policy map over every decision state of the MDP."""

import json
from collections import Counter

import numpy as np
import pytest

from tests.support import scenario_toml, valid
from twinguard.generator import parse_scenario, write_model
from twinguard.verifier import storm
from twinguard.verifier.core import contract, schemas
from twinguard.verifier.planning import Checker, schedulers

# "safe" (cost 1, twice) beats "fast" (cost 3): the min-cost scheduler flies safe, which arms the
# boolean on the way; "fast" reaches a state (s=2, armed=false) the scheduler never visits.
ARMED = """mdp
module m
  s : [0..3] init 0;
  armed : bool init false;
  [safe] s=0 -> 0.9:(s'=1)&(armed'=true) + 0.1:(s'=3);
  [fast] s=0 -> 0.7:(s'=2) + 0.3:(s'=3);
  [safe] s=1 -> 0.9:(s'=2) + 0.1:(s'=3);
  [stop] s>=2 -> true;
endmodule
rewards "cost"
  [safe] true : 1;
  [fast] true : 3;
endrewards
label "goal" = s=2;
label "crash" = s=3;
label "done" = s>=2;
"""


def _valuation(model, state, variables):
    v = json.loads(str(model.state_valuations.to_json(state)))
    return [v[x] for x in variables]


def _reached(mdp, sched):
    """MDP state -> its scheduled action, for every state the scheduler reaches from the initial
    one (a search over the MDP's own rows, not the induced chain)."""
    ex = storm.export_arrays(mdp)
    choices = ex.groups[:-1] + storm.scheduler_choices(sched, mdp.nr_states)
    seen, todo = {}, [int(mdp.initial_states[0])]
    while todo:
        s = todo.pop()
        if s in seen:
            continue
        c = int(choices[s])
        seen[s] = ex.action_of(c)
        row = ex.matrix[c]
        todo += [int(t) for t, p in zip(row.indices, row.data) if p > 0]
    return seen


@pytest.fixture(scope="module")
def armed(tmp_path_factory):
    path = tmp_path_factory.mktemp("sched") / "armed.prism"
    path.write_text(ARMED)
    built = storm.build(path)
    return built, Checker(built.program).analyse(built.model, 0.5)


def test_export_writes_one_row_per_reachable_state(armed, tmp_path):
    built, a = armed
    out = tmp_path / "deep" / "scheduler.json"
    summary = schedulers.export(a.induced, built.program, built.variables, out, objective="min_cost")
    doc = valid(out)
    assert doc["schema"] == schemas.SCHEDULER == "twinguard.scheduler/1"
    assert doc["objective"] == "min_cost" and doc["kind"] == "memoryless deterministic"
    assert doc["variables"] == ["s", "armed", "action"]
    reached = _reached(built.model, a.scheduler)
    expected = sorted((_valuation(built.model, s, built.variables) + [act] for s, act in reached.items()), key=str)
    assert sorted(doc["states"], key=str) == expected
    assert len(doc["states"]) == a.induced.nr_states == 5 < built.model.nr_states
    assert [2, False, "stop"] not in doc["states"]  # only fast gets there
    assert doc["states"][doc["initial_state"]] == [0, False, "safe"]
    assert summary == {
        "reachable_states": 5,
        "actions": {"stop": 3, "safe": 2},
        "initial_action": "safe",
        "initial_valuation": {"s": 0, "armed": False},
    }


def test_booleans_are_written_as_json_booleans(armed, tmp_path):
    built, a = armed
    schedulers.export(a.induced, built.program, built.variables, tmp_path / "s.json", objective="x")
    doc = valid(tmp_path / "s.json")
    assert {type(row[1]) for row in doc["states"]} == {bool}
    assert {type(row[0]) for row in doc["states"]} == {int}
    assert (tmp_path / "s.json").read_text().endswith("\n")


def test_the_max_safety_scheduler_exports_too(armed, tmp_path):
    built, a = armed
    summary = schedulers.export(
        a.safest_induced, built.program, built.variables, tmp_path / "safe.json", objective="max_safety"
    )
    assert summary["initial_action"] == "safe"
    assert valid(tmp_path / "safe.json")["objective"] == "max_safety"


def test_summary_counts_actions_most_frequent_first():
    rows = [[0, "a"], [1, "b"], [2, "b"], [3, "c"], [4, "a"], [5, "b"]]
    s = schedulers.summary(rows, rows[3])
    assert s == {"reachable_states": 6, "actions": {"b": 3, "a": 2, "c": 1}, "initial_action": "c"}
    assert list(s["actions"]) == ["b", "a", "c"]
    assert schedulers.summary([], None)["initial_action"] is None


@pytest.fixture(scope="module")
def uav(tmp_path_factory):
    d = tmp_path_factory.mktemp("uav")
    s = parse_scenario(scenario_toml(width=3, height=2, targets=((2, 1),), no_fly=((1, 0),), failure_level=2), "t.toml")
    prism, _ = write_model(s, d)
    built = storm.build(prism, stochastic_by_construction=True)
    mdp = built.instantiate({"q_gen": 0.1, "q_agg": 0.3})
    return s, built, mdp, Checker(built.program).analyse(mdp, 0.5)


def test_uav_scheduler_has_one_row_per_reachable_state(uav, tmp_path):
    _, built, mdp, a = uav
    summary = schedulers.export(a.induced, built.program, built.variables, tmp_path / "s.json", objective="min_cost")
    doc = valid(tmp_path / "s.json")
    reached = _reached(mdp, a.scheduler)
    assert len(doc["states"]) == len(reached) == summary["reachable_states"] == a.induced.nr_states
    assert sorted(doc["states"]) == sorted(_valuation(mdp, s, built.variables) + [act] for s, act in reached.items())
    assert summary["actions"] == dict(Counter(r[-1] for r in doc["states"]))
    assert {"wear", "stop"} <= set(summary["actions"])  # the scheduler file keeps every step


def test_policy_map_leaves_out_wear_and_stop_and_every_action_is_enabled(uav, tmp_path):
    s, built, mdp, a = uav
    info = schedulers.export_policy_map(
        mdp, a.scheduler, built, tmp_path / "policy_map.json", objective="min_cost", damage={"initial": [0, 0]}
    )
    doc = valid(tmp_path / "policy_map.json")
    assert doc["schema"] == schemas.POLICY_MAP and doc["objective"] == "min_cost"
    assert doc["variables"] == built.variables + ["action"] and doc["damage"] == {"initial": [0, 0]}
    assert doc["initial"] == dict(zip(built.variables, _valuation(mdp, mdp.initial_states[0], built.variables)))
    assert info == {
        "path": str(tmp_path / "policy_map.json"),
        "objective": "min_cost",
        "decision_states": len(doc["states"]),
    }

    # independently: each state's enabled actions from Storm's choice labeling
    tm = mdp.transition_matrix
    enabled, chosen = {}, {}
    choices = storm.scheduler_choices(a.scheduler, mdp.nr_states)
    for st in range(mdp.nr_states):
        key = tuple(_valuation(mdp, st, built.variables))
        rows = range(tm.get_row_group_start(st), tm.get_row_group_end(st))
        enabled[key] = {lab for r in rows for lab in mdp.choice_labeling.get_labels_of_choice(r)}
        chosen[key] = set(mdp.choice_labeling.get_labels_of_choice(rows[0] + int(choices[st])))
    decision_states = {k for k, acts in enabled.items() if acts - set(contract.NOT_DECISIONS)}
    table = s.actions()
    assert len(doc["states"]) == len(decision_states)
    for row in doc["states"]:
        key, action = tuple(row[:-1]), row[-1]
        assert action not in contract.NOT_DECISIONS
        assert action in enabled[key] and action in table
        assert chosen[key] == {action}
    assert {tuple(r[:-1]) for r in doc["states"]} == decision_states
    # every decision state, not only those the scheduler reaches
    reached = {tuple(_valuation(mdp, st, built.variables)) for st in _reached(mdp, a.scheduler)}
    assert decision_states - reached


def test_policy_map_follows_the_scheduler_it_is_given(uav, tmp_path):
    _, built, mdp, a = uav
    schedulers.export_policy_map(mdp, a.scheduler, built, tmp_path / "cost.json", objective="min_cost")
    schedulers.export_policy_map(mdp, a.safest, built, tmp_path / "safe.json", objective="max_safety")
    cost = {tuple(r[:-1]): r[-1] for r in valid(tmp_path / "cost.json")["states"]}
    safe = {tuple(r[:-1]): r[-1] for r in valid(tmp_path / "safe.json")["states"]}
    assert cost.keys() == safe.keys()
    # the max-safety scheduler flies gently where the min-cost one takes the cheaper aggressive manoeuvre
    assert cost != safe
    assert (
        Counter(v.split("_")[0] for v in safe.values())["gentle"]
        > Counter(v.split("_")[0] for v in cost.values())["gentle"]
    )
    assert np.isclose(a.safest_scheduler_safety.value, a.max_safety.value, rtol=1e-6)
