"""The costs of a generated model are named constants (issue 24, item 17): ``const double
cost_NAME = VALUE;`` per manoeuvre and ``const double failure_cost = VALUE;``, the scenario's
values. The numbers are those of the scenario (the independent reference solver agrees), and a
sweep over a cost through the constant -- its value removed, then given as a constant, as
``prism -const`` / ``storm --constants`` do -- gives the numbers of the scenario with that cost."""

from __future__ import annotations

import json
import re

import pytest
from click.testing import CliRunner

from tests.support import scenario_toml, uav_reference
from twinguard.generator import parse_scenario, write_model
from twinguard.verifier import storm
from twinguard.verifier.cli import main
from twinguard.verifier.planning import Checker

Q = {"q_gen": 0.05, "q_agg": 0.2}
TINY = dict(width=3, height=3, failure_level=3, no_fly=((1, 1),))


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.mark.parametrize("failure", [0, 100, 2500])
def test_the_numbers_are_the_scenarios(tmp_path, failure):
    scenario = parse_scenario(scenario_toml(failure_cost=failure, **TINY), "c.toml")
    prism, _ = write_model(scenario, tmp_path)
    assert f"const double failure_cost = {failure};" in prism.read_text()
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
    text = (gen / "base.prism").read_text()
    # a defined constant cannot be set (Storm: "Illegally defining already defined constant"; PRISM
    # likewise): the file says to remove the value for a sweep
    r = run("verify", gen / "base.prism", "--const", "failure_cost=700", "--out", tmp_path / "refused")
    assert r.exit_code == 2 and "already defined constant 'failure_cost'" in r.output, r.output
    open_costs = tmp_path / "open.prism"
    open_costs.write_text(re.sub(r"const double (failure_cost|cost_aggressive) = [^;]+;", r"const double \1;", text))
    for failure, aggressive in ((0, 10), (700, 10), (700, 3)):
        swept = tmp_path / f"swept-{failure}-{aggressive}"
        consts = ["--const", f"failure_cost={failure}", "--const", f"cost_aggressive={aggressive}"]
        r = run("verify", open_costs, *consts, "--q-gen", Q["q_gen"], "--q-agg", Q["q_agg"], "--out", swept)
        assert r.exit_code in (0, 1, 3), r.output
        scenario = tmp_path / f"s-{failure}-{aggressive}.toml"
        scenario.write_text(scenario_toml(name="s", failure_cost=failure, aggressive=aggressive, **TINY))
        direct = tmp_path / f"direct-{failure}-{aggressive}"
        r = run("verify", scenario, "--q-gen", Q["q_gen"], "--q-agg", Q["q_agg"], "--out", direct)
        assert r.exit_code in (0, 1, 3), r.output
        assert _min_cost(swept) == _min_cost(direct)
