"""The costs of a generated model are named constants (issue 24, item 17): ``cost_NAME`` per
manoeuvre and ``failure_cost``, declared *undefined* with the scenario's value as twinguard's default
(``const double failure_cost; // twinguard-default: 100``), because PRISM's ``-const`` and Storm's
``--constants`` refuse to set a constant the file gives a value. twinguard's numbers are the
scenario's (the independent reference solver agrees), and a sweep through ``--const`` on the
generated file as it is gives the numbers of the scenario with that cost."""

from __future__ import annotations

import json
import re

import pytest
from click.testing import CliRunner

from tests.support import scenario_toml, uav_reference
from twinguard.generator import parse_scenario, write_model
from twinguard.verifier import storm
from twinguard.verifier.cli import main
from twinguard.verifier.core import defaults
from twinguard.verifier.core.errors import ModelError
from twinguard.verifier.planning import Checker

Q = {"q_gen": 0.05, "q_agg": 0.2}
TINY = dict(width=3, height=3, failure_level=3, no_fly=((1, 1),))


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.mark.parametrize("failure", [0, 100, 2500])
def test_the_numbers_are_the_scenarios(tmp_path, failure):
    scenario = parse_scenario(scenario_toml(failure_cost=failure, **TINY), "c.toml")
    prism, props = write_model(scenario, tmp_path)
    text = prism.read_text()
    assert f"const double failure_cost; // twinguard-default: {failure}\n" in text
    assert not re.search(r"^const double \w+ =", text, re.M)  # no cost has a value PRISM would keep
    # the .props' command lines give PRISM and Storm the costs with the parameters
    assert f",failure_cost={failure}\n" in props.read_text()
    built = storm.build(prism, values=Q)
    result = Checker(built.program).analyse(built.model, 0.5)
    want = uav_reference(scenario, Q)  # computed from the scenario, without the model's text
    assert result.min_cost.value == pytest.approx(want["min_cost"], rel=1e-6)
    assert result.max_safety.value == pytest.approx(want["max_safety"], rel=1e-6)


def _min_cost(report_dir) -> float:
    return json.loads((report_dir / "report.json").read_text())["results"]["min_cost"]["value"]


def test_a_sweep_through_the_constants_gives_the_scenarios_numbers(tmp_path):
    base = tmp_path / "base.toml"
    base.write_text(scenario_toml(name="base", failure_cost=100, **TINY))
    gen = tmp_path / "gen"
    assert run("generate", base, "-o", gen).exit_code == 0
    for failure, aggressive in ((100, 10), (0, 10), (700, 10), (700, 3)):
        swept = tmp_path / f"swept-{failure}-{aggressive}"
        consts = ["--const", f"failure_cost={failure}", "--const", f"cost_aggressive={aggressive}"]
        r = run("verify", gen / "base.prism", *consts, "--q-gen", Q["q_gen"], "--q-agg", Q["q_agg"], "--out", swept)
        assert r.exit_code in (0, 1, 3), r.output
        scenario = tmp_path / f"s-{failure}-{aggressive}.toml"
        scenario.write_text(scenario_toml(name="s", failure_cost=failure, aggressive=aggressive, **TINY))
        direct = tmp_path / f"direct-{failure}-{aggressive}"
        r = run("verify", scenario, "--q-gen", Q["q_gen"], "--q-agg", Q["q_agg"], "--out", direct)
        assert r.exit_code in (0, 1, 3), r.output
        assert _min_cost(swept) == _min_cost(direct)


def test_storm_refuses_to_set_a_constant_with_a_value(tmp_path):
    """Why the costs are left undefined: a constant written with its value cannot be swept."""
    gen = tmp_path / "gen"
    base = tmp_path / "base.toml"
    base.write_text(scenario_toml(name="base", failure_cost=100, **TINY))
    assert run("generate", base, "-o", gen).exit_code == 0
    fixed = tmp_path / "fixed.prism"
    fixed.write_text(
        re.sub(
            r"const double (\w+); // twinguard-default: (\S+)",
            r"const double \1 = \2;",
            (gen / "base.prism").read_text(),
        )
    )
    r = run("verify", fixed, "--const", "failure_cost=700", "--q-gen", 0.05, "--q-agg", 0.2, "--out", tmp_path / "no")
    assert r.exit_code == 2 and "already defined constant 'failure_cost'" in r.output, r.output


def test_inspect_shows_the_defaults(tmp_path):
    scenario = parse_scenario(scenario_toml(failure_cost=100, **TINY), "c.toml")
    prism, _ = write_model(scenario, tmp_path)
    d = storm.describe(prism)
    entry = {c["name"]: c for c in d["constants"]}
    assert entry["failure_cost"]["value"] == "100" and entry["failure_cost"].get("default") is True
    assert entry["q_gen"]["defined"] is False and "default" not in entry["q_gen"]
    given = {c["name"]: c for c in storm.describe(prism, constants={"failure_cost": "7"})["constants"]}
    assert given["failure_cost"]["value"] == "7" and "default" not in given["failure_cost"]


@pytest.mark.parametrize(
    ("line", "problem"),
    [
        ("const double c = 3; // twinguard-default: 4", "belongs on the declaration"),
        ("// twinguard-default: 4", "belongs on the declaration"),
        ("const double c; // twinguard-default: four", "is not a number"),
        ("const int n; // twinguard-default: 2.5", "is not an integer"),
    ],
)
def test_a_malformed_default_is_an_error_naming_the_line(line, problem):
    with pytest.raises(ModelError, match=problem) as e:
        defaults.defaults(f"mdp\n{line}\n", "m.prism")
    assert e.value.line == 2 and e.value.file == "m.prism"


def test_a_second_default_is_an_error():
    with pytest.raises(ModelError, match="second default"):
        defaults.defaults("const double c; // twinguard-default: 1\nconst double c; // twinguard-default: 2\n")
    assert defaults.defaults(defaults.declaration("c", "2.5e-3")) == {"c": "2.5e-3"}
