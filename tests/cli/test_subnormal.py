"""A subnormal damage probability (issue 24, item 10): ``--q-agg 1e-310`` failed in verify with an
ExprTk parse error naming a temporary file, while evaluate accepted it. Storm cannot read a value in
(0, 2.2250738585072014e-308) back (its expression evaluator rejects the token), so every command
refuses one alike, with the range, before any work; 0 and the smallest normal double are accepted."""

from __future__ import annotations

import json
import re
import sys

import pytest
from click.testing import CliRunner

from tests.support import scenario_toml, valid
from twinguard.verifier import storm
from twinguard.verifier.cli import main
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.options import SMALLEST_PROBABILITY, check_probability

SUBNORMAL = "1e-310"
SAID = "is a subnormal number: a probability must be 0 or at least 2.2250738585072014e-308"


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("subnormal") / "run"
    r = run("verify", "--q-gen", "0.01", "--q-agg", "0.1", "--out", out, "--no-html")
    assert r.exit_code in (0, 1), r.output
    return out


@pytest.mark.parametrize(
    "args",
    [
        ["verify", "--q-gen", "0.01", "--q-agg", SUBNORMAL],
        ["verify", "--q-gen", "0.01", "--param", f"q_agg={SUBNORMAL}"],
        ["predict", "--q-gen", "0.01", "--q-agg", SUBNORMAL, "--horizon", "2"],
        ["monitor", "--true-q-agg", SUBNORMAL, "--steps", "1", "--no-html"],
        ["monitor", "--true-param", f"q_agg={SUBNORMAL}", "--steps", "1", "--no-html"],
    ],
)
def test_every_command_refuses_a_subnormal_probability_alike(tmp_path, args):
    out = tmp_path / "out"
    r = run(*args, "--out", out)
    assert r.exit_code == 2, r.output
    assert SAID in r.output and "ExprTk" not in r.output
    assert not out.exists()  # refused before any work


@pytest.mark.parametrize(
    "args",
    [
        ["--q-gen", "0.01", "--q-agg", SUBNORMAL],
        ["--region", f"{SUBNORMAL}<=q_gen<=0.05,0.05<=q_agg<=0.2"],
    ],
)
def test_evaluate_refuses_it_too(run_dir, args):
    r = run("evaluate", run_dir, *args)
    assert r.exit_code == 2 and SAID in r.output, r.output  # evaluate had accepted it


def test_the_smallest_normal_double_and_zero_are_accepted(tmp_path):
    smallest = repr(sys.float_info.min)
    assert float(smallest) == SMALLEST_PROBABILITY
    for q_gen, q_agg, out in (("0.01", smallest, tmp_path / "a"), ("0", "0.1", tmp_path / "b")):
        r = run("verify", "--q-gen", q_gen, "--q-agg", q_agg, "--out", out, "--no-html")
        assert r.exit_code in (0, 1, 3), r.output
        assert (out / "report.json").is_file()
        report = json.loads((out / "report.json").read_text())  # explained, or saying why not
        assert (out / "explanation.json").is_file() != ("explanation_omitted" in report), report.get(
            "explanation_omitted"
        )


def test_a_scenario_and_a_props_file_are_held_to_the_same_rule(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text(scenario_toml(true_agg=SUBNORMAL))
    r = run("monitor", scenario, "--steps", "1", "--out", tmp_path / "m", "--no-html")
    assert r.exit_code == 2 and "parameters.q_agg.true" in r.output and SAID in r.output, r.output
    gen = tmp_path / "gen"
    assert run("generate", "uav_delivery", "-o", gen).exit_code == 0
    props = gen / "uav_delivery.props"
    props.write_text(re.sub(r"(twinguard-setting: q_agg\s*=\s*)\S+", rf"\g<1>{SUBNORMAL}", props.read_text()))
    assert SUBNORMAL in props.read_text()
    r = run("verify", gen / "uav_delivery.prism", "--out", tmp_path / "v", "--no-html")
    assert r.exit_code == 2 and SAID in r.output and "uav_delivery.props" in r.output, r.output


def test_the_library_refuses_it_before_storm_sees_it(tmp_path):
    r = run("generate", "uav_delivery", "-o", tmp_path)
    assert r.exit_code == 0
    with pytest.raises(UsageError, match="parameter q_agg = 1e-310 " + SAID):
        storm.build(tmp_path / "uav_delivery.prism", values={"q_gen": 0.01, "q_agg": 1e-310})
    built = storm.build(tmp_path / "uav_delivery.prism")
    with pytest.raises(UsageError, match=SAID):
        built.instantiate({"q_gen": 0.01, "q_agg": 1e-310})
    assert check_probability(0.0, "q") == 0.0 and check_probability(1.0, "q") == 1.0


@pytest.mark.parametrize("q_agg", ["1e-300", repr(SMALLEST_PROBABILITY)])
def test_the_smallest_probabilities_beside_zero_are_certified(tmp_path, q_agg):
    """``--q-gen 0 --q-agg 1e-300`` ended in a certificate disagreement (exit 4): the max-safety
    scheduler's chain, whose safety Storm's graph analysis proves to be 1, holds cycles left only
    with probability 1e-300 (1 - 1e-300 is stored as 1.0), and the scipy re-check solved them
    numerically to 0. The re-check now decides probabilities 0 and 1 on the graph, as Storm does."""
    scenario = tmp_path / "tiny.toml"
    scenario.write_text(scenario_toml(width=3, height=3, failure_level=3, no_fly=((1, 1),)))
    out = tmp_path / "out"
    r = run("verify", scenario, "--q-gen", "0", "--q-agg", q_agg, "--out", out, "--no-html", "--no-explain")
    assert r.exit_code == 0, r.output
    report = valid(out / "report.json")
    assert report["certificate"]["ok"], report["certificate"]
    assert report["results"]["max_safety"] == {"value": 1.0, "lower": 1.0, "upper": 1.0}
    assert report["results"]["safest_scheduler_safety"]["lower"] == 1.0
