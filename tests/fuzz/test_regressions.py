"""Inputs the fuzz tests found that break a rule, kept as regression cases. Each is a strict xfail
until the library is fixed (then the marker goes): the test states the documented behaviour."""

from __future__ import annotations

import json
import mmap
import shutil
import sys
import time

import pytest

from tests.fuzz.harness import invoke, problems
from tests.support import scenario_toml

RING = """mdp
const int N = 3;
module m
  s : [0..N+1] init 0;
  [step] s<N -> 0.6:(s'=s+1) + 0.39:(s'=max(0,s-3)) + 0.01:(s'=N+1);
  [stay] s>=N -> true;
endmodule
rewards "cost"
  [step] true : 1;
endrewards
label "goal" = s=N;
label "crash" = s=N+1;
"""


def defect(reason: str):
    return pytest.mark.xfail(strict=True, raises=AssertionError, reason=reason)


def assert_clean_refusal(run, where: str | None = None):
    """Exit 2 with one 'error: ...' line (naming ``where``), nothing else wrong."""
    assert problems(run, {2}, time_limit=120) == [], run.describe()
    assert run.code == 2, run.describe()
    if where is not None:
        assert where in run.error, run.describe()


def test_the_memory_limit_does_not_count_pages_shared_with_the_parent(tmp_path):
    """(Found by the fuzzing: the child's resident memory counted file pages the parent had resident,
    so a 324-state model under --max-states 20000 was sometimes refused.)"""
    from twinguard.verifier.core.errors import LimitError
    from twinguard.verifier.storm import run_isolated

    path = tmp_path / "data"
    path.write_bytes(b"\x01" * (64 << 20))
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:

        def read_all():
            total = sum(m[i] for i in range(0, len(m), 4096))
            time.sleep(0.3)  # (the limit is polled every 50 ms)
            return total

        assert read_all() == 64 << 8  # resident in this process now
        try:
            assert run_isolated(read_all, what="reading", seconds=30, memory=32 << 20) == 64 << 8
        except LimitError as e:
            raise AssertionError(f"refused: {e}") from None


def test_an_integer_beyond_float_range_in_a_scenario_is_bad_input(tmp_path):
    path = tmp_path / "big.toml"
    path.write_text(scenario_toml(prior_gen=(2, 10**400)))
    run = invoke(["verify", path, "--no-html", "--out", tmp_path / "out"], how="clirunner")
    assert_clean_refusal(run, f"{path}:")


def test_an_integer_of_5000_digits_in_a_scenario_is_bad_input(tmp_path):
    path = tmp_path / "digits.toml"
    path.write_text(scenario_toml(failure_cost="1" * 5000))
    run = invoke(["verify", path, "--no-html", "--out", tmp_path / "out"], how="clirunner")
    assert_clean_refusal(run, f"{path}:")


def test_a_key_with_a_newline_is_a_one_line_error(tmp_path):
    path = tmp_path / "key.toml"
    path.write_text(scenario_toml() + '\n["a\\nb"]\nx = 1\n')
    run = invoke(["verify", path, "--no-html", "--out", tmp_path / "out"], how="clirunner")
    assert_clean_refusal(run, f"{path}:")


def test_an_invalid_property_is_a_one_line_error(tmp_path):
    path = tmp_path / "ring.prism"
    path.write_text(RING)
    run = invoke(
        ["verify", path, "--property", 'Pmax=? [F "goal"', "--no-html", "--out", tmp_path / "out"], how="clirunner"
    )
    assert_clean_refusal(run)


def test_a_stream_line_with_a_5000_digit_integer_is_an_error_naming_the_line(tmp_path):
    scenario = tmp_path / "tiny.toml"
    scenario.write_text(scenario_toml(true_gen=0.1, true_agg=0.2))
    obs = tmp_path / "obs.jsonl"
    obs.write_text('{"action": "gentle_north", "next": {"x": ' + "1" * 5000 + "}}\n")
    run = invoke(
        ["monitor", scenario, "--observations", obs, "--log", tmp_path / "run" / "mission.jsonl", "--no-html"],
        how="fork",
    )
    assert_clean_refusal(run, f"{obs}:1:")


ZERO_COST_LOOP = """mdp
module m
  s : [0..2] init 0;
  [a0] s<2 -> 3/10:(s'=s+1) + 7/10:(s'=0);
  [a1] s<2 -> 1/2:(s'=2) + 1/2:(s'=s);
  [stay] true -> true;
endmodule
rewards "cost"
  [a0] true : 1;
  [a1] true : 2;
endrewards
label "done" = s=2;
"""


def test_a_value_storm_gives_no_bounds_for_is_not_decided_as_if_it_had_them(tmp_path):
    path = tmp_path / "loop.prism"
    path.write_text(ZERO_COST_LOOP)
    run = invoke(
        ["verify", path, "--property", 'R{"cost"}min<=4 [F "done"]', "--no-html", "--out", tmp_path / "out"],
        how="clirunner",
    )
    assert problems(run, {0, 1, 2, 3}, time_limit=120) == [], run.describe()
    if run.code != 2:
        [prop] = json.loads((tmp_path / "out" / "report.json").read_text())["properties"]
        assert prop["lower"] <= 4.0 <= prop["upper"], prop  # the exact value is 4
        assert prop["verdict"] != "violated", prop


ONE_VALUE_RANGE = """mdp
module m
  s : [0..0] init 0;
  t : [0..1] init 1;
  [a] true -> 0.5:(s'=0) + 0.5:(t'=1);
endmodule
label "goal" = t=0;
"""


def test_a_variable_with_a_one_value_range_does_not_change_the_answer(tmp_path):
    path = tmp_path / "one.prism"
    path.write_text(ONE_VALUE_RANGE)
    run = invoke(
        ["verify", path, "--property", 'Pmax=? [F "goal"]', "--no-html", "--out", tmp_path / "out"], how="clirunner"
    )
    assert problems(run, {0, 2}, time_limit=120) == [], run.describe()
    if run.code == 0:
        report = json.loads((tmp_path / "out" / "report.json").read_text())
        assert report["model"]["states"] == 1, report["model"]
        [prop] = report["properties"]
        assert prop["lower"] <= 0.0 <= prop["upper"], prop


EMPTY_REWARD = """mdp
module m
  s : [0..1] init 0;
  [a] false -> (s'=1);
endmodule
label "goal" = s=1;
label "crash" = s=1;
rewards "cost"
  [a] true : 10;
endrewards
"""


@pytest.mark.parametrize("mode", ["penalty", "constrained"])
def test_an_empty_reward_structure_is_not_a_storm_failure(tmp_path, mode):
    path = tmp_path / "empty.prism"
    path.write_text(EMPTY_REWARD)
    run = invoke(
        ["verify", path, "--mode", mode, "--threshold", "0.5", "--no-html", "--out", tmp_path / "out"], how="clirunner"
    )
    assert problems(run, {0, 1, 2, 3}, time_limit=120) == [], run.describe()


GOAL_AND_CRASH = """mdp
module m
  s : [0..2] init 0;
  [a] s=0 -> 0.5:(s'=1) + 0.5:(s'=2);
endmodule
label "goal" = s!=1;
label "crash" = s<2;
rewards "cost"
  [a] true : 1;
endrewards
"""


def test_an_initial_state_that_is_goal_and_crash_is_not_a_storm_failure(tmp_path):
    path = tmp_path / "both.prism"
    path.write_text(GOAL_AND_CRASH)
    run = invoke(["verify", path, "--no-html", "--out", tmp_path / "out"], how="clirunner")
    assert problems(run, {0, 1, 2, 3}, time_limit=120) == [], run.describe()


@pytest.fixture
def mission(tmp_path):
    """A finished mission of the tiny scenario: (scenario, run folder)."""
    scenario = tmp_path / "tiny.toml"
    scenario.write_text(scenario_toml(true_gen=0.1, true_agg=0.2))
    run = invoke(["monitor", scenario, "--seed", 1, "--log", tmp_path / "run" / "mission.jsonl", "--no-html"])
    assert run.code in (0, 1, 5), run.describe()
    return scenario, tmp_path / "run"


@pytest.mark.parametrize("command", ["resume", "report"])
def test_a_log_line_with_a_5000_digit_integer_is_refused_naming_the_line(mission, command):
    scenario, run_dir = mission
    log = run_dir / "mission.jsonl"
    lines = log.read_text().splitlines()
    lines[2] = lines[2].replace('"t":1,', '"t":' + "1" * 5000 + ",", 1)
    log.write_text("\n".join(lines) + "\n")
    args = ["monitor", scenario, "--log", log, "--resume", "--no-html"] if command == "resume" else ["report", run_dir]
    assert_clean_refusal(invoke(args), "mission.jsonl:3:")


def test_a_refused_resume_leaves_the_log_alone(mission):
    """(Found by the fuzzing: read_log cut the incomplete last line before the checks refused the log.)"""
    scenario, run_dir = mission
    log = run_dir / "mission.jsonl"
    lines = log.read_text().splitlines()
    assert json.loads(lines[2])["cumulative_cost"] == 25.0
    lines[2] = lines[2].replace('"cumulative_cost":25.0', '"cumulative_cost":24.0', 1)
    log.write_text("\n".join(lines))  # and the summary without its newline
    before = log.read_bytes()
    shutil.copyfile(log, run_dir / "evidence.jsonl")
    run = invoke(["monitor", scenario, "--log", log, "--resume", "--no-html"])
    assert run.code == 2 and "mission.jsonl:3:" in run.error, run.describe()
    assert log.read_bytes() == before, "the refused resume changed the log"


def test_resume_after_the_last_step_restores_the_final_policy_map(mission):
    scenario, run_dir = mission
    log = run_dir / "mission.jsonl"
    lines = log.read_text().splitlines(keepends=True)
    assert json.loads(lines[-1])["kind"] == "summary"
    log.write_text("".join(lines[:-1]))  # as a kill left it: the last step, no summary ...
    (run_dir / "policy_final.json").unlink()  # ... and no final policy map yet
    run = invoke(["monitor", scenario, "--log", log, "--resume", "--no-html"])
    assert run.code in (0, 1, 5), run.describe()
    assert json.loads(log.read_text().splitlines()[-1])["kind"] == "summary"
    assert (run_dir / "policy_final.json").is_file()


def test_every_known_defect_has_its_regression_and_every_regression_is_known():
    from tests.fuzz.known import KNOWN

    module = sys.modules[__name__]
    xfails = {
        name
        for name, f in vars(module).items()
        if name.startswith("test_")
        and any(m.name == "xfail" and m.kwargs.get("strict") for m in getattr(f, "pytestmark", []))
    }
    named = {t for k in KNOWN.values() for t in k.regressions}
    assert named == xfails, (sorted(named - xfails), sorted(xfails - named))


PARETO_HANG = """mdp
module m
  s : [0..3] init 0;
  [a0_0] s=0 -> 4/8:(s'=1) + 4/8:(s'=3);
  [a0_1] s=0 -> 1/11:(s'=0) + 10/11:(s'=3);
  [a0_2] s=0 -> 1/5:(s'=1) + 4/5:(s'=2);
  [a1_0] s=1 -> 1/7:(s'=0) + 4/7:(s'=1) + 1/7:(s'=2) + 1/7:(s'=3);
  [a1_1] s=1 -> 1/2:(s'=0) + 1/2:(s'=3);
  [stop] s>=2 -> true;
endmodule
rewards "cost"
  [a0_0] true : 4;
  [a0_1] true : 0;
  [a0_2] true : 0;
  [a1_0] true : 1;
  [a1_1] true : 4;
endrewards
label "goal" = s=2;
label "crash" = s=3;
label "done" = s>=2;
"""


def test_the_constrained_pareto_search_answers_within_its_time(tmp_path):
    """Storm's sound value iteration never converged on the weighted objective P - w * cost at the
    weight where the two extreme schedulers tie (found by test_constrained's random models): the
    weighted-sum checker proposes schedulers with plain value iteration, and each is certified."""
    path = tmp_path / "pareto.prism"
    path.write_text(PARETO_HANG)
    # threshold 0: the free scheduler (cost 0); 0.5: the mixture of it with the safest one (safety
    # 13/14, cost 1/2) that puts the safety on 0.5, cost 7/26
    for p, cost in ((0.0, 0.0), (0.5, 7 / 26)):
        out = tmp_path / f"out{p}"
        run = invoke(
            ["verify", path, "--mode", "constrained", "--threshold", str(p), "--no-html", "--out", out],
            how="subprocess",
            timeout=20,
        )
        assert problems(run, {0}, time_limit=20) == [], run.describe()
        assert run.code == 0, run.describe()
        optimal = json.loads((out / "report.json").read_text())["constrained"]["optimal"]
        assert optimal["cost"] == pytest.approx(cost, abs=1e-8)
        assert optimal["safety"] >= p


ZERO_COST_CHAIN = """mdp
module m
  s : [0..6] init 0;
  [a0_0] s=0 -> 3/13:(s'=1) + 10/13:(s'=5);
  [a0_1] s=0 -> 3/24:(s'=0) + 9/24:(s'=4) + 9/24:(s'=5) + 3/24:(s'=6);
  [a1_0] s=1 -> 4/16:(s'=2) + 8/16:(s'=3) + 4/16:(s'=6);
  [a1_1] s=1 -> 3/5:(s'=4) + 2/5:(s'=6);
  [a1_2] s=1 -> 8/23:(s'=1) + 6/23:(s'=5) + 9/23:(s'=6);
  [a2_0] s=2 -> 1/11:(s'=0) + 9/11:(s'=1) + 1/11:(s'=5);
  [a2_1] s=2 -> 1/17:(s'=2) + 7/17:(s'=4) + 9/17:(s'=5);
  [a2_2] s=2 -> 5/22:(s'=1) + 9/22:(s'=2) + 8/22:(s'=5);
  [a3_0] s=3 -> 3/6:(s'=2) + 3/6:(s'=5);
  [a4_0] s=4 -> 6/9:(s'=2) + 3/9:(s'=5);
  [a4_1] s=4 -> 3/12:(s'=0) + 9/12:(s'=6);
  [a4_2] s=4 -> 6/10:(s'=0) + 2/10:(s'=4) + 2/10:(s'=6);
  [stop] s>=5 -> true;
endmodule
rewards "cost"
  [a0_0] true : 4;
  [a0_1] true : 5;
  [a4_2] true : 5;
endrewards
label "goal" = s=5;
label "crash" = s=6;
label "done" = s>=5;
"""


def test_a_chain_storm_leaves_without_an_upper_bound_is_answered(tmp_path):
    """(Found by test_constrained's random models.) The min-cost scheduler pays 4 once, then every
    state has value 0 and zero-cost cycles; Storm's sound engine reported its chain's cost as 4 with
    bounds [0, -], and twinguard refused the model. The chain's cost now gets twinguard's own
    inductive bounds (twinguard.verifier.core.inductive)."""
    path = tmp_path / "zero_cost.prism"
    path.write_text(ZERO_COST_CHAIN)
    out = tmp_path / "out"
    run = invoke(["verify", path, "--threshold", "0.9", "--no-html", "--out", out], how="clirunner")
    assert problems(run, {0}, time_limit=120) == [], run.describe()
    report = json.loads((out / "report.json").read_text())
    cost = report["results"]["scheduler_cost"]
    assert cost["lower"] <= 4.0 <= cost["upper"] and cost["upper"] - cost["lower"] < 1e-6


INFINITE_REWARD = """mdp
module m
  s : [0..2] init 0;
  [a] s=0 -> 1/2:(s'=1) + 1/2:(s'=2);
  [b] s=0 -> (s'=1);
  [stay] s>0 -> true;
endmodule
label "goal" = s=1;
label "crash" = s=2;
label "done" = s>0;
rewards "cost"
  [a] true : 1;
  [b] true : 1/0;
endrewards
"""


@pytest.mark.parametrize("mode", [["--mode", "penalty"], ["--mode", "constrained", "--threshold", "0.1"]])
def test_an_infinite_reward_is_refused(tmp_path, mode):
    """(Found by the PRISM fuzz campaign.) A reward of 1/0 builds as infinity: penalty mode ended in
    a certificate disagreement (exit 4) and constrained mode in Storm's multi() dying by SIGFPE
    (exit 4). Bad input: exit 2, naming the reward structure, the state and the action."""
    path = tmp_path / "inf.prism"
    path.write_text(INFINITE_REWARD)
    run = invoke(["verify", path, *mode, "--no-html", "--out", tmp_path / "out"], how="clirunner")
    assert_clean_refusal(run, 'reward structure "cost": the state-action reward at [s=0], action b is inf')
