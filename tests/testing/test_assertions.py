"""The assertions of twinguard.testing pass on what holds and fail, saying what and where, on what
does not -- among them a deliberately wrong scheduler, caught with a clear message."""

import json
import math

import pytest
from click.testing import CliRunner

from tests.testing.helpers import DETOUR, detour, storm_scheduler
from twinguard.testing import (
    assert_bounds_contain,
    assert_cost_at_most,
    assert_safety_at_least,
    assert_safety_over_box,
    assert_verified,
    reference_evaluation,
)
from twinguard.verifier.cli import main
from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.planning import Checker

Q = {"q_gen": 0.05, "q_agg": 0.1}
START = "(x=0, y=0, k=0, z1=0, z2=0, pending=0)"


def _wrong(path):
    """The scheduler with one deliberate bug: at the start it flies east, into the no-fly cell."""
    doc = json.loads(path.read_text())
    doc["states"][doc["initial_state"]][-1] = "gentle_east"
    wrong = path.with_name("scheduler_wrong.json")
    wrong.write_text(json.dumps(doc))
    return wrong


def test_a_deliberately_wrong_scheduler_is_caught_with_a_clear_message(tmp_path):
    model = detour()
    right = storm_scheduler(model, Q, tmp_path)
    r = assert_safety_at_least(model, right, 0.9, params=Q)  # Storm's plan flies round the no-fly cell
    assert r.safety.lower >= 0.9
    with pytest.raises(AssertionError) as e:
        assert_safety_at_least(model, _wrong(right), 0.9, params=Q)
    assert str(e.value) == (
        f"{tmp_path / 'scheduler_wrong.json'} is not safe enough: P[!crash U goal] from {START} at "
        "q_gen=0.05, q_agg=0.1 is 0.0 < 0.9 (bounds [0.0, 0.0]; reference: exact rational elimination of its "
        "induced chain, 3 states)"
    )


def test_a_scheduler_too_expensive_is_caught(tmp_path):
    model = detour()
    right = storm_scheduler(model, Q, tmp_path)
    cost = assert_cost_at_most(model, right, 1000.0, params=Q).cost
    with pytest.raises(AssertionError, match=r"is too expensive: the expected cost from \(x=0.* > 10.0 \(bounds \["):
        assert_cost_at_most(model, right, 10.0, params=Q)
    assert 10.0 < cost.value < 1000.0


def test_safety_over_a_box_is_certified_and_the_worst_point_named(tmp_path):
    model = detour()
    right = storm_scheduler(model, Q, tmp_path, "max_safety")
    box = {"q_gen": (0.1, 0.3), "q_agg": (0.1, 0.3)}
    check = assert_safety_over_box(model, right, 0.8, box, samples=4)
    # safety falls as damage grows: the worst point is as safe as the box's far corner (the safest
    # plan flies gentle manoeuvres only, so q_agg does not matter), and it is a corner
    far = reference_evaluation(model, right, {"q_gen": 0.3, "q_agg": 0.3})
    assert check.worst.params["q_gen"] == 0.3 and check.worst.safety_exact == far.safety_exact
    assert len(check.points) == 4 + 4
    assert check.certified.lower <= check.worst.safety.lower and check.certified.upper >= max(
        p.safety.upper for p in check.points
    )
    # a threshold above the worst point: violated there
    with pytest.raises(AssertionError) as e:
        assert_safety_over_box(model, right, 0.9, "0.1<=q_gen<=0.3,0.1<=q_agg<=0.3", samples=0)
    assert str(e.value).startswith(
        f"{right} is not safe enough over 0.1<=q_gen<=0.3,0.1<=q_agg<=0.3: the worst point found is "
        "q_gen=0.3, q_agg=0.1 with P[!crash U goal] [0.83960569, 0.8396056900000001] < 0.9 (reference: exact"
    )
    # a threshold between the certified lower bound and the worst point found: not proven
    p = (check.certified.lower + check.worst.safety.lower) / 2
    assert check.certified.lower < p < check.worst.safety.lower
    with pytest.raises(
        AssertionError, match=r">= .* over .* is not proven: the certified lower bound is .*worst point"
    ):
        assert_safety_over_box(model, right, p, box, samples=0)
    # the deliberately wrong scheduler: unsafe everywhere
    with pytest.raises(AssertionError, match="scheduler_wrong.json is not safe enough over .*: the worst point found"):
        assert_safety_over_box(model, _wrong(right), 0.5, box, samples=0)


def test_a_box_that_misses_a_parameter_is_bad_input(tmp_path):
    model = detour()
    right = storm_scheduler(model, Q, tmp_path)
    with pytest.raises(UsageError, match="box must bound every parameter; missing: q_agg"):
        assert_safety_over_box(model, right, 0.5, {"q_gen": (0.1, 0.2)})
    with pytest.raises(UsageError, match="q_gen in \\[0, 0.2\\] must satisfy 0 < LO <= HI < 1"):
        assert_safety_over_box(model, right, 0.5, "0<=q_gen<=0.2,0.1<=q_agg<=0.2")


def test_bounds_contain_numbers_and_overlap_intervals():
    b = Bounds(0.5, 0.4, 0.6)
    assert_bounds_contain(b, 0.6)
    assert_bounds_contain({"lower": 0.4, "upper": 0.6}, Bounds(0.61, 0.59, 0.7))  # they overlap
    assert_bounds_contain(Bounds(math.inf, math.inf, math.inf), math.inf)
    with pytest.raises(AssertionError, match=r"^x: the bounds \[0.4, 0.6\] do not contain 0.7 \(0.1 above the upper"):
        assert_bounds_contain(b, 0.7, what="x")
    with pytest.raises(AssertionError, match=r"do not overlap, so one of them is wrong"):
        assert_bounds_contain(b, Bounds(0.3, 0.2, 0.35))
    with pytest.raises(UsageError, match="has no lower and upper bound"):
        assert_bounds_contain(0.5, 0.5)


def test_verified_reports_pass_and_others_say_why(tmp_path):
    scenario = tmp_path / "detour.toml"
    scenario.write_text(DETOUR)
    run = CliRunner().invoke(
        main, ["verify", str(scenario), "--threshold", "0.5", "--no-html", "-o", str(tmp_path / "ok"), "-q"]
    )
    assert run.exit_code == 0, run.output
    assert_verified(tmp_path / "ok")
    assert_verified(tmp_path / "ok" / "report.json")
    report = json.loads((tmp_path / "ok" / "report.json").read_text())
    assert_verified(report)
    run = CliRunner().invoke(
        main, ["verify", str(scenario), "--threshold", "1", "--no-html", "-o", str(tmp_path / "no"), "-q"]
    )
    assert run.exit_code == 1, run.output
    with pytest.raises(AssertionError) as e:
        assert_verified(tmp_path / "no")
    assert str(e.value).startswith(
        f"{tmp_path / 'no' / 'report.json'}: the verdict is 'violated', not 'holds': Verdict: VIOLATED -- "
    )
    report["certificate"] = {"ok": False, "checks": [{"check": "min-cost scheduler cost", "ok": False}]}
    with pytest.raises(AssertionError, match="^the report: the certificate disagrees: min-cost scheduler cost$"):
        assert_verified(report)
    with pytest.raises(UsageError, match="has no verdict"):
        assert_verified({"schema": "twinguard.safety-report/1"})


def test_verified_reads_a_checkers_analysis():
    model = detour()
    checker = Checker(model.built.program)
    assert_verified(checker.analyse(model.built.instantiate(Q), 0.5))
    with pytest.raises(
        AssertionError, match="^Analysis: the verdict is 'violated', not 'holds': P.*against threshold 1.0"
    ):
        assert_verified(checker.analyse(model.built.instantiate(Q), 1.0))


def test_an_almost_surely_safe_scheduler_is_safe_at_one():
    # no damage at all: flying round the no-fly cell is safe with probability exactly 1 (a graph fact)
    model = detour()
    q0 = {"q_gen": 0.0, "q_agg": 0.0}
    rows = {(0, 0): "gentle_north", (0, 1): "gentle_east", (1, 1): "gentle_east", (2, 1): "gentle_south"}

    def route(state):
        return rows.get((state["x"], state["y"]))

    r = assert_safety_at_least(model, route, 1.0, params=q0)
    assert r.safety_exact == 1 and reference_evaluation(model, route, q0).cost_exact == 4 * 25
