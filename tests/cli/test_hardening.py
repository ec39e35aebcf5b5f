"""Regression tests of the fuzzing campaign's findings (issue 13): each input once gave a wrong
answer, a crash, a hang or a misleading exit code; now each gets a sound answer or a one-line error
with exit code 2 -- through the command line, as a user meets them."""

from __future__ import annotations

import json
import subprocess
import sys
from fractions import Fraction

import pytest
import stormpy
from click.testing import CliRunner

from tests.support import collision_toml, scenario_toml
from twinguard.verifier.cli import main
from twinguard.verifier.core.defaults import file_defaults


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def one_line_error(r) -> str:
    assert "Traceback" not in r.output and "internal error" not in r.output, r.output
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    return lines[0]


COIN = """mdp
const double p;
module m
  s : [0..2] init 0;
  [a] s=0 -> p:(s'=1) + (1-p):(s'=2);
  [b] s=0 -> 0.5:(s'=1) + 0.5:(s'=2);
  [] s>0 -> true;
endmodule
rewards "cost"
  [a] true : 1;
  [b] true : 2;
endrewards
label "goal" = s=1;
label "crash" = s=2;
"""


@pytest.fixture
def coin(tmp_path):
    path = tmp_path / "in" / "coin.prism"
    path.parent.mkdir()
    path.write_text(COIN)
    return path


# -- wrong answers -----------------------------------------------------------------------------------


def test_a_manoeuvre_name_that_prefixes_another_action_is_credited_exactly(tmp_path):
    """`fast` (q_agg, cost 10) flown north is the action fast_north; the manoeuvre `fast_north`
    (q_gen, cost 25) must not take it: the trial goes to q_agg and the step costs 10."""
    text = (
        scenario_toml(true_gen=0.1, true_agg=0.2)
        .replace("[manoeuvres.gentle]", "[manoeuvres.fast_north]")
        .replace("[manoeuvres.aggressive]", "[manoeuvres.fast]")
    )
    path = tmp_path / "in" / "prefix.toml"
    path.parent.mkdir()
    path.write_text(text)
    stream = tmp_path / "in" / "obs.jsonl"
    stream.write_text(json.dumps({"action": "fast_north", "next": {"x": 0, "y": 1, "k": 0, "z1": 0, "z2": 0}}) + "\n")
    log = tmp_path / "run" / "mission.jsonl"
    r = run("monitor", path, "--observations", stream, "--log", log, "--no-html")
    assert r.exit_code in (5, 6), r.output  # the stream paused (with or without an alert)
    step = [json.loads(line) for line in log.read_text().splitlines()][2]
    assert step["observation"]["action"] == "fast_north"
    assert step["observation"]["parameter"] == "q_agg" and step["observation"]["cost"] == 10.0


def test_a_parameter_outside_the_probabilities_takes_its_value(coin, tmp_path):
    r = run(
        "verify",
        coin,
        "--param",
        "p=0.3",
        "--property",
        "Pmax=? [F (s=1 & p=0.3)]",
        "--json",
        "--no-html",
        "--out",
        tmp_path / "out",
    )
    (prop,) = json.loads(r.stdout)["properties"]
    assert prop["lower"] <= 0.5 <= prop["upper"] and prop["value"] == pytest.approx(0.5)


def test_a_filter_is_refused_rather_than_answered_for_the_initial_state(coin, tmp_path):
    r = run(
        "verify",
        coin,
        "--param",
        "p=0.3",
        "--property",
        'filter(max, Pmax=? [F "goal"], "goal")',
        "--out",
        tmp_path / "out",
    )
    assert r.exit_code == 2 and "filter" in one_line_error(r)


# -- crashes and hangs ---------------------------------------------------------------------------------

CRASHING = {
    "division by zero": "mdp\nmodule m\n  s : [0..1] init 0;\n  [a] s=0 -> 1/0:(s'=1);\nendmodule\n",
    "3000 nested parentheses": "mdp\nmodule m\n  s : [0..1] init 0;\n  [a] s=0 -> 1:(s'="
    + "(" * 3000
    + "1"
    + ")" * 3000
    + ");\nendmodule\n",
}


@pytest.mark.parametrize("name", list(CRASHING))
@pytest.mark.parametrize("command", [("verify",), ("inspect",), ("inspect", "--no-build")])
def test_a_file_that_kills_storm_is_an_input_error(tmp_path, name, command):
    path = tmp_path / "crash.prism"
    path.write_text(CRASHING[name])
    r = run(command[0], path, *command[1:], *(["--out", tmp_path / "out"] if command[0] == "verify" else []))
    assert r.exit_code == 2
    assert "Storm crashed (SIG" in one_line_error(r) and str(path) in r.stderr


def test_a_label_of_200000_terms_is_an_input_error(tmp_path):
    path = tmp_path / "big.prism"
    terms = " | ".join(f"s={i % 2}" for i in range(200_000))
    path.write_text(
        "mdp\nmodule m\n  s : [0..1] init 0;\n  [a] s=0 -> (s'=1);\n  [a] s=1 -> (s'=0);\n"
        f"endmodule\nlabel \"goal\" = {terms};\n"
    )
    r = run("inspect", path)
    assert r.exit_code == 2 and "Storm crashed" in one_line_error(r)


def test_a_huge_grid_is_refused_at_once_with_its_estimate(tmp_path):
    path = tmp_path / "huge.toml"
    path.write_text(scenario_toml(width=200, height=200, targets=((199, 199),), failure_level=8))
    # in a process of its own: off a terminal every stage of the work is a line on stderr
    r = subprocess.run(
        [sys.executable, "-m", "twinguard", "verify", str(path), "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 2, r.stderr
    errors = [line for line in r.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "may have up to" in errors[0] and "--max-states 2,000,000" in errors[0]
    # at once: refused before any work -- no stage (rendering, parsing, building) was started
    assert "[twinguard]" not in r.stderr, r.stderr
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").glob("*.prism"))


def test_a_long_encounter_is_refused_with_its_estimate(tmp_path):
    path = tmp_path / "long.toml"
    path.write_text(collision_toml(horizon=500, bands=10))
    r = run("monitor", path, "--seed", 1, "--log", tmp_path / "run" / "m.jsonl")
    assert r.exit_code == 2 and "may have up to" in one_line_error(r)


def test_a_model_too_large_for_its_state_limit_is_stopped_by_its_memory(tmp_path):
    path = tmp_path / "grid.prism"
    path.write_text(
        "mdp\nmodule m\n  x : [0..3000] init 0;\n  y : [0..3000] init 0;\n"
        "  [a] x<3000 -> (x'=x+1);\n  [b] y<3000 -> (y'=y+1);\n  [c] x=3000 & y=3000 -> true;\n"
        "endmodule\n"
    )
    r = run("inspect", path, "--max-states", 50000)
    assert r.exit_code == 2
    assert "--max-states 50,000" in one_line_error(r) and "building" in r.stderr


def test_a_huge_step_bound_is_refused(coin, tmp_path):
    r = run(
        "verify", coin, "--param", "p=0.3", "--property", 'Pmax=? [F<=99999999999 "goal"]', "--out", tmp_path / "out"
    )
    assert r.exit_code == 2 and "step bound" in one_line_error(r)


@pytest.mark.parametrize("q", ["1e-12", "1e-9", "0.9999"])
def test_extreme_damage_probabilities_get_sound_answers(tmp_path, q):
    path = tmp_path / "tiny.toml"
    path.write_text(scenario_toml())
    r = run(
        "verify", path, "--q-gen", q, "--q-agg", q, "--json", "--no-html", "--time-limit", 60, "--out", tmp_path / "out"
    )
    assert r.exit_code in (0, 1, 3), r.output
    report = json.loads(r.stdout)
    assert report["certificate"]["ok"]
    b = report["results"]["max_safety"]
    assert 0 <= b["lower"] <= b["value"] <= b["upper"] <= 1


def test_epsilon_is_an_upper_tail(tmp_path):
    r = run("verify", "--estimator", "worst", "--epsilon", "0.999999999999", "--out", tmp_path / "out")
    assert r.exit_code == 2 and "epsilon" in r.output


def test_bounds_contain_the_exact_rational_value(tmp_path):
    """Collision avoidance at q = 3/100, 1/10: Storm reported lower = upper 4 ulp below the exact
    value; widened by the rounding error, the bounds hold it."""
    out = tmp_path / "out"
    r = run("verify", "collision_avoidance", "--q-gen", "0.03", "--q-agg", "0.1", "--json", "--no-html", "--out", out)
    b = json.loads(r.stdout)["results"]["max_safety"]
    prog = stormpy.parse_prism_program(str(out / "collision_avoidance.prism"))
    costs = ",".join(f"{k}={v}" for k, v in file_defaults(out / "collision_avoidance.prism").items())
    prog, _ = stormpy.instantiate_constants(prog, f"q_gen=3/100,q_agg=1/10,{costs}")  # costs: the file's defaults
    prop = stormpy.parse_properties('Pmax=? [ !"crash" U "goal" ]', prog)[0]
    exact_model = stormpy.build_model[stormpy.Rational](prog, [prop])
    v = stormpy.model_checking(exact_model, prop, environment=stormpy.environments.exact())
    exact = Fraction(str(v[exact_model.initial_states[0]].value))
    assert Fraction(b["lower"]) <= exact <= Fraction(b["upper"])
    assert b["lower"] < b["upper"]  # never a zero-width "sound" interval


# -- exit codes and messages -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "prop,fragment",
    [
        ('Pmax=? [F "nowhere"]', 'label "nowhere"'),
        ('R{"fuel"}min=? [F "goal"]', 'reward structure "fuel"'),
        ('P=? [F "goal"]', "minimal or maximal"),
        ('Pmax=? [F<=-1 "goal"]', "non-negative"),
    ],
)
def test_mistakes_in_a_property_are_input_errors(coin, tmp_path, prop, fragment):
    r = run("verify", coin, "--param", "p=0.3", "--property", prop, "--out", tmp_path / "out")
    assert r.exit_code == 2 and fragment in one_line_error(r)


def test_a_cost_beyond_the_exact_range_is_refused_at_its_field(tmp_path):
    path = tmp_path / "cost.toml"
    path.write_text(scenario_toml(gentle=1e19))
    r = run("verify", path, "--out", tmp_path / "out")
    assert r.exit_code == 2 and "field 'manoeuvres.gentle.cost'" in one_line_error(r)


def test_an_echoed_input_is_cut(tmp_path):
    path = tmp_path / "long.toml"
    path.write_text(scenario_toml().replace('name = "tiny"', f'name = "{"x" * 5_000_000}"'))
    r = run("verify", path, "--out", tmp_path / "out")
    assert r.exit_code == 2 and len(one_line_error(r)) < 2000 and "more characters" in r.stderr


def test_negative_probabilities_name_the_line(tmp_path):
    path = tmp_path / "neg.prism"
    path.write_text(
        "mdp\nmodule m\n  s : [0..1] init 0;\n  [a] s=0 -> -0.5:(s'=1) + 1.5:(s'=0);\nendmodule\n"
        "label \"goal\" = s=1;\n"
    )
    r = run("verify", path, "--property", 'Pmax=? [F "goal"]', "--out", tmp_path / "out")
    assert r.exit_code == 2 and f"{path}:4:" in one_line_error(r)
