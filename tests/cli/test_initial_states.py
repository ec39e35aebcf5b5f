"""A model with several initial states (issue 24, item 1): a user property is decided over all of
them, as PRISM and Storm's command line do -- a bound holds only if it holds in every initial state,
is violated if it is violated in one, inconclusive otherwise -- and ``=?`` reports each initial
state's value and their range; the analyses that compute at one state refuse such a model, naming
its initial states."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from twinguard.verifier.cli import main
from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.validate import validate_file
from twinguard.verifier.planning.properties import over_initial_states
from twinguard.verifier.storm import UserProperty

# from s=1 the model wins (reward 1 on the way), from s=2 it loses (reward 2)
TWO_STARTS = """mdp
module m
  s : [0..3];
  t : [0..1];
  [a] s=1 -> (s'=3);
  [a] s=2 -> (s'=0);
  [a] s=0 | s=3 -> true;
endmodule
init {init} endinit
label "win" = s=3;
label "fin" = s=3 | s=0;
rewards "r"
  s=1 : 1;
  s=2 : 2;
endrewards
"""
# the same with the safety analysis' labels and reward: it computes at one state
WITH_SAFETY = TWO_STARTS.replace('label "win"', 'label "goal" = s=3;\nlabel "crash" = s=0;\nlabel "win"').replace(
    "rewards \"r\"", "rewards \"cost\"\n  [a] true : 1;\nendrewards\nrewards \"r\""
)
INITS = ["(s=1 | s=2) & t=0", "(s=2 | s=1) & t=0", "s>=1 & s<=2 & t=0"]


def verify(tmp_path, text: str, *args):
    model = tmp_path / "two.prism"
    model.write_text(text)
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["verify", str(model), "--out", str(out), "--no-html", "--force", *map(str, args)])
    return r, out


def properties(out) -> dict[str, dict]:
    validate_file(out / "report.json")  # the new fields follow the schema
    return {p["property"]: p for p in json.loads((out / "report.json").read_text())["properties"]}


@pytest.mark.parametrize("init", INITS)
def test_a_bound_must_hold_in_every_initial_state(tmp_path, init):
    # before the fix: decided at Storm's first initial state only (HOLDS or VIOLATED by the order)
    r, out = verify(
        tmp_path,
        TWO_STARTS.format(init=init),
        "--property",
        'P>=0.5 [F "win"]',
        "--property",
        'R{"r"}<=1.5 [F "fin"]',
        "--property",
        'R{"r"}<=2.5 [F "fin"]',
        "--property",
        'Pmax=? [F "win"]',
    )
    assert r.exit_code == 1, r.output  # violated: in the initial state s=2
    props = properties(out)
    p = props['P>=0.5 [F "win"]']
    assert p["verdict"] == "violated" and p["upper"] < 0.5
    assert {s["state"]["s"]: s["verdict"] for s in p["initial_states"]} == {1: "holds", 2: "violated"}
    assert props['R{"r"}<=1.5 [F "fin"]']["verdict"] == "violated"  # one initial state has reward 2
    assert props['R{"r"}<=1.5 [F "fin"]']["lower"] == pytest.approx(2.0)
    assert props['R{"r"}<=2.5 [F "fin"]']["verdict"] == "holds"  # every initial state has reward <= 2.5
    q = props['Pmax=? [F "win"]']
    assert q["verdict"] is None and q["range"] == [0.0, 1.0]
    assert q["lower"] <= 0.0 and q["upper"] >= 1.0  # the bounds enclose every initial state's value
    assert sorted((s["state"]["s"], s["value"]) for s in q["initial_states"]) == [(1, 1.0), (2, 0.0)]
    assert "0 to 1 over 2 initial states" in r.stdout
    assert "initial state (s=1, t=0): 1" in r.stdout and "initial state (s=2, t=0): 0" in r.stdout
    assert "in every initial state" in p["meaning"]
    md = (out / "report.md").read_text()
    assert "initial state \\(s=2, t=0\\)" in md


def test_one_initial_state_keeps_its_report(tmp_path):
    r, out = verify(tmp_path, TWO_STARTS.format(init="s=1 & t=0"), "--property", 'P>=0.5 [F "win"]')
    assert r.exit_code == 0, r.output
    p = properties(out)['P>=0.5 [F "win"]']
    assert "initial_states" not in p and "range" not in p and p["verdict"] == "holds"
    assert "initial state" not in r.stdout


def _up(comparison, bound):
    return UserProperty(text="P", formula=None, comparison=comparison, bound=bound)


@pytest.mark.parametrize(
    "comparison, states, verdict",
    [
        (">=", [Bounds(0.6, 0.6, 0.6), Bounds(0.5, 0.49, 0.51)], "inconclusive"),  # one state straddles
        (">=", [Bounds(0.6, 0.6, 0.6), Bounds(0.7, 0.7, 0.7)], "holds"),
        (">=", [Bounds(0.5, 0.49, 0.51), Bounds(0.4, 0.4, 0.4)], "violated"),  # one violated wins
        ("<=", [Bounds(0.4, 0.4, 0.4), Bounds(0.5, 0.49, 0.51)], "inconclusive"),
        ("<", [Bounds(0.4, 0.4, 0.4), Bounds(0.6, 0.6, 0.6)], "violated"),
        (">", [Bounds(0.6, 0.6, 0.6), Bounds(0.9, 0.9, 0.9)], "holds"),
    ],
)
def test_the_rule_over_initial_states(comparison, states, verdict):
    b, got = over_initial_states(_up(comparison, 0.5), dict(enumerate(states)))
    assert got == verdict
    assert b.lower <= b.value <= b.upper


def test_the_safety_analysis_refuses_several_initial_states(tmp_path):
    r, _ = verify(tmp_path, WITH_SAFETY.format(init="(s=1 | s=2) & t=0"))
    assert r.exit_code == 2, r.output
    assert (
        "the safety analysis needs exactly one initial state; the model has 2 initial states: (s=1, t=0), (s=2, t=0)"
        in r.output
    )
    assert "pick one with --from-state" in r.output
    r, out = verify(tmp_path, WITH_SAFETY.format(init="(s=1 | s=2) & t=0"), "--from-state", "s=1", "--threshold", "0")
    assert r.exit_code == 0, r.output  # one start chosen: the safety analysis runs from it
    assert json.loads((out / "report.json").read_text())["from_state"] == {"s": 1, "t": 0}


def test_from_state_must_name_a_variable_the_initial_states_disagree_on(tmp_path):
    r, _ = verify(tmp_path, WITH_SAFETY.format(init="(s=1 | s=2) & t=0"), "--from-state", "t=0")
    assert r.exit_code == 2, r.output
    assert "leaves out s, whose initial value differs between the model's 2 initial states" in r.output
