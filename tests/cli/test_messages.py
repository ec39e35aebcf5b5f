"""Issue 24, item 13: messages that name the real problem -- a reward bound is a reward
structure's name, not a label's; a property Storm checks as LTL is not a zero-reward loop;
init ... endinit is the initial states, not a placeholder; global variables are listed; an open structural constant says how
to give it (or not to build)."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from twinguard.verifier.cli import main
from twinguard.verifier.core.validate import validate

MODEL = """mdp
const double p;
const int N;
module m
  s : [0..N] init 0;
  [go] s<N -> p:(s'=s+1) + (1-p):(s'=s);
  [stay] s=N -> (s'=s);
endmodule
label "a" = s=N;
rewards "cost"
  [go] true : 1;
endrewards
"""

BLOCK = """mdp
module m
  s : [0..2];
  b : bool;
  [go] s=0 -> 0.5:(s'=1) + 0.5:(s'=2);
  [stay] s>0 -> (s'=s);
endmodule
init (s=0 | s=1) & !b endinit
label "a" = s=1;
"""


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def error_line(r) -> str:
    assert "Traceback" not in r.output and "internal error" not in r.output, r.output
    lines = [line for line in r.stderr.splitlines() if line.startswith("error: ")]
    assert r.exit_code == 2 and len(lines) == 1, r.output
    return lines[0]


@pytest.fixture
def model(tmp_path):
    path = tmp_path / "n.prism"
    path.write_text(MODEL)
    return path


def _verify(model, tmp_path, prop):
    return run("verify", model, "--const", "N=3", "--param", "p=0.5", "--property", prop, "-q", "-o", tmp_path / "o")


def test_a_reward_bound_names_a_reward_structure_not_a_label(model, tmp_path):
    line = error_line(_verify(model, tmp_path, 'Pmax=? [F{"nope"}<=5 "a"]'))
    assert 'names the reward structure "nope", which the model lacks (reward structures: cost)' in line
    # a reward bound on a reward the model has is refused as what it is (Storm checks it only at
    # the initial states), not as a missing label
    line = error_line(_verify(model, tmp_path, 'Pmax=? [F{"cost"}<=5 "a"]'))
    assert "label" not in line and "bounds a path by a reward" in line and "F<=K" in line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("prop", ['Pmax=? [X X "a"]', 'Pmax=? [F G "a"]'])
def test_an_ltl_path_formula_is_not_called_a_zero_reward_loop(model, tmp_path, prop):
    r = _verify(model, tmp_path, prop)
    assert r.exit_code == 2, r.output  # Storm gives no sound bounds: refused, not decided
    line = [x for x in r.stderr.splitlines() if x.startswith("error: ")][0]
    assert "without sound bounds" in line and "zero-reward" not in line
    assert "nests temporal operators" in line and "one temporal operator per P" in line


def test_a_zero_reward_loop_keeps_its_hint(tmp_path):
    path = tmp_path / "loop.prism"
    path.write_text(
        "mdp\nmodule m\n s : [0..2] init 0;\n [loop] s=0 -> (s'=0);\n [go] s=0 -> 0.5:(s'=1) + 0.5:(s'=2);\n"
        ' [stop] s>0 -> true;\nendmodule\nrewards "cost"\n [go] true : 1;\nendrewards\nlabel "a" = s>0;\n'
    )
    r = run("verify", path, "--property", 'R{"cost"}min=? [F "a"]', "-q", "-o", tmp_path / "o")
    assert r.exit_code == 2 and "zero-reward loop" in r.stderr, r.output


def test_inspect_shows_an_init_block_as_the_initial_states(tmp_path):
    path = tmp_path / "b.prism"
    path.write_text(BLOCK)
    r = run("inspect", path)
    assert r.exit_code == 0 and "notinitialized" not in r.output, r.output
    assert "  s : [0..2]\n" in r.output and "  b : bool\n" in r.output
    assert "initial states (init ... endinit): (((s = 0) | (s = 1)) & !(b))" in r.output
    doc = json.loads(run("inspect", path, "--json").stdout)
    assert validate(doc) == "twinguard.inspect/1"
    assert [v["init"] for v in doc["modules"][0]["variables"]] == [None, None]
    assert doc["initial_states"] == "(((s = 0) | (s = 1)) & !(b))"


GLOBALS = """mdp
global g : [0..3] init 1;
global flag : bool init false;
module m
  s : [0..2] init 0;
  [a] s<2 -> 0.5:(s'=s+1)&(g'=min(g+1,3)) + 0.5:(s'=s);
  [b] s=2 -> (s'=2)&(flag'=true);
endmodule
label "goal" = s=2;
"""


def test_inspect_lists_the_global_variables(tmp_path):
    """A file's global variables were missing from inspect (it listed the modules' only)."""
    path = tmp_path / "g.prism"
    path.write_text(GLOBALS)
    r = run("inspect", path)
    assert r.exit_code == 0, r.output
    assert "global variables:\n  g : [0..3] init 1\n  flag : bool init false\nmodule m (2 commands):\n" in r.output
    doc = json.loads(run("inspect", path, "--json").stdout)
    assert validate(doc) == "twinguard.inspect/1"
    assert [(v["name"], v["type"], v["range"], v["init"]) for v in doc["globals"]] == [
        ("g", "int", ["0", "3"], "1"),
        ("flag", "bool", None, "false"),
    ]
    assert [v["name"] for v in doc["modules"][0]["variables"]] == ["s"]


def test_inspect_of_an_open_structural_constant_says_what_to_do(model):
    line = error_line(run("inspect", model))
    assert line == (
        f"error: {model}: the constant N has no value, and the model cannot be built without it (only an "
        "undefined double constant can stay a parameter) (give it with --const N=VALUE, or describe the "
        "file without building it: --no-build)"
    )
    r = run("inspect", model, "--no-build", "--json")
    assert r.exit_code == 0 and json.loads(r.stdout)["modules"][0]["variables"][0]["init"] == "0"
    assert "initial_states" not in json.loads(r.stdout)
    assert run("inspect", model, "--const", "N=2").exit_code == 0
