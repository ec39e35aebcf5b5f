"""Checker.analyse on a hand-written two-action corridor whose values are computed by hand, and the
certificate's agreement rule (twinguard.verifier.planning.certificate)."""

import numpy as np
import pytest

from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds, verdict_of
from twinguard.verifier.core.errors import ModelError, UsageError
from twinguard.verifier.core.tolerances import ROUNDING
from twinguard.verifier.planning import Certificate, Checker, Spec, agree

# s=0: "safe" goes on to s=1 with 0.9 (else crash), "fast" reaches the goal with 0.7 (else crash);
# s=1: "safe" reaches the goal with 0.9. Each manoeuvre costs 1; "fast" also pays pen times its
# crash probability 0.3.
#   Pmax = 0.81 (safe, safe). Rmin: fast costs 1 + 0.3 pen, safe costs 1 + 0.9 * 1 = 1.9.
#   pen = 0: the min-cost scheduler flies fast (safety 0.7, cost 1);
#   pen = 10: fast costs 4, so it flies safe twice (safety 0.81, cost 1.9).
CORRIDOR = """mdp
const int pen;
module m
  s : [0..3] init 0;
  [safe] s=0 -> 0.9:(s'=1) + 0.1:(s'=3);
  [fast] s=0 -> 0.7:(s'=2) + 0.3:(s'=3);
  [safe] s=1 -> 0.9:(s'=2) + 0.1:(s'=3);
  [stop] s>=2 -> true;
endmodule
rewards "cost"
  [safe] true : 1;
  [fast] true : 1 + 0.3*pen;
endrewards
label "goal" = s=2;
label "crash" = s=3;
label "done" = s>=2;
"""
EXPECTED = {
    0: {"max_safety": 0.81, "min_cost": 1.0, "scheduler_safety": 0.7, "scheduler_cost": 1.0},
    10: {"max_safety": 0.81, "min_cost": 1.9, "scheduler_safety": 0.81, "scheduler_cost": 1.9},
}


@pytest.fixture(scope="module")
def corridor_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("checker") / "corridor.prism"
    path.write_text(CORRIDOR)
    return path


@pytest.fixture(scope="module", params=[0, 10])
def corridor(request, corridor_path):
    return request.param, storm.build(corridor_path, {"pen": str(request.param)})


def _close(b: Bounds, v: float):
    return b.lower - 1e-9 <= v <= b.upper + 1e-9 and b.value == pytest.approx(v, rel=1e-6)


def test_analyse_gives_the_hand_computed_values(corridor):
    pen, built = corridor
    a = Checker(built.program).analyse(built.model, 0.75)
    for name, v in EXPECTED[pen].items():
        assert _close(getattr(a, name), v), (name, getattr(a, name), v)
    assert _close(a.safest_scheduler_safety, 0.81)
    assert a.results()["max_safety"] == a.max_safety.as_dict()
    assert set(a.results()) - {"stopping"} == {
        "max_safety",
        "min_cost",
        "scheduler_safety",
        "scheduler_cost",
        "safest_scheduler_safety",
    }


def test_the_certificate_is_ok_and_names_its_checks(corridor):
    pen, built = corridor
    a = Checker(built.program).analyse(built.model, 0.75)
    assert a.certificate.ok and a.certificate.failed == []
    names = [c["check"] for c in a.certificate.checks]
    assert names == [
        "min-cost scheduler attains the minimum cost",
        "max-safety scheduler attains the maximum safety",
        "min-cost scheduler safety",
        "min-cost scheduler cost",
        "max-safety scheduler safety",
    ]
    recomputed = {c["check"]: c["recomputed"]["value"] for c in a.certificate.checks}
    assert recomputed["min-cost scheduler safety"] == pytest.approx(EXPECTED[pen]["scheduler_safety"], rel=1e-12)
    assert recomputed["min-cost scheduler cost"] == pytest.approx(EXPECTED[pen]["scheduler_cost"], rel=1e-12)
    assert recomputed["max-safety scheduler safety"] == pytest.approx(0.81, rel=1e-12)


@pytest.mark.parametrize("threshold", [0.0, 0.5, 0.7, 0.75, 0.81, 0.9, 1.0])
def test_the_verdict_is_verdict_of_the_schedulers_safety(corridor, threshold):
    pen, built = corridor
    a = Checker(built.program).analyse(built.model, threshold)
    assert a.threshold == threshold
    assert a.verdict == verdict_of(a.scheduler_safety, threshold)
    assert a.feasible == (a.max_safety.upper >= threshold)


def test_the_verdicts_by_hand(corridor_path):
    cheap = storm.build(corridor_path, {"pen": "0"})
    careful = storm.build(corridor_path, {"pen": "10"})
    assert Checker(cheap.program).analyse(cheap.model, 0.75).verdict == "violated"  # 0.7 < 0.75
    assert Checker(careful.program).analyse(careful.model, 0.75).verdict == "holds"  # 0.81 >= 0.75
    assert Checker(cheap.program).analyse(cheap.model, 0.5).verdict == "holds"
    infeasible = Checker(careful.program).analyse(careful.model, 0.85)
    assert infeasible.verdict == "violated" and not infeasible.feasible


def test_the_schedulers_fly_the_expected_actions(corridor):
    pen, built = corridor
    a = Checker(built.program).analyse(built.model, 0.5)
    ex = storm.export_arrays(built.model)
    init = built.model.initial_states[0]
    act = lambda sched: ex.action_of(int(ex.groups[init] + storm.scheduler_choice(sched, init)))
    assert act(a.scheduler) == ("fast" if pen == 0 else "safe")
    assert act(a.safest) == "safe"
    assert a.induced.nr_states == (3 if pen == 0 else 4)  # fast never visits s=1
    assert a.safest_induced.nr_states == 4


def test_independent_recomputes_the_induced_chain(corridor):
    pen, built = corridor
    checker = Checker(built.program)
    a = checker.analyse(built.model, 0.5)
    again = checker.independent(a.induced, ("safety", "cost"))
    assert again["safety"] == Bounds.exact(again["safety"].value)
    assert again["safety"].value == pytest.approx(EXPECTED[pen]["scheduler_safety"], rel=1e-12)
    assert again["cost"].value == pytest.approx(EXPECTED[pen]["scheduler_cost"], rel=1e-12)
    assert set(checker.independent(a.induced, ("safety",))) == {"safety"}


def test_a_spec_without_done_uses_goal_or_crash(corridor_path, tmp_path):
    path = tmp_path / "nodone.prism"
    path.write_text(CORRIDOR.replace('label "done" = s>=2;\n', ""))
    built = storm.build(path, {"pen": "10"})
    with pytest.raises(ModelError, match='no label "done"'):
        Checker(built.program)
    a = Checker(built.program, Spec().without_done()).analyse(built.model, 0.75)
    assert _close(a.min_cost, 1.9) and _close(a.scheduler_safety, 0.81) and a.certificate.ok


@pytest.mark.parametrize(
    "spec, match",
    [
        (Spec(goal="home"), 'no label "home"'),
        (Spec(crash="boom"), 'no label "boom"'),
        (Spec(reward="time"), 'no reward structure "time"'),
    ],
)
def test_a_missing_label_or_reward_is_a_model_error(corridor, spec, match):
    _, built = corridor
    with pytest.raises(ModelError, match=match) as e:
        Checker(built.program, spec)
    assert e.value.hint


def test_other_names_for_the_labels(tmp_path):
    path = tmp_path / "renamed.prism"
    text = CORRIDOR.replace('"goal"', '"home"').replace('"crash"', '"lost"').replace('"cost"', '"fuel"')
    path.write_text(text.replace('label "done" = s>=2;\n', ""))
    built = storm.build(path, {"pen": "0"})
    a = Checker(built.program, Spec(goal="home", crash="lost", reward="fuel", done=None)).analyse(built.model, 0.6)
    assert _close(a.scheduler_safety, 0.7) and a.verdict == "holds"


@pytest.mark.parametrize("threshold", [-0.01, 1.01, float("nan")])
def test_a_threshold_outside_zero_one_is_a_usage_error(corridor, threshold):
    _, built = corridor
    with pytest.raises(UsageError, match="threshold must be a probability"):
        Checker(built.program).analyse(built.model, threshold)


@pytest.mark.parametrize("precision", [0.0, 1.0, -1e-6])
def test_a_precision_outside_zero_one_is_a_usage_error(corridor, precision):
    _, built = corridor
    with pytest.raises(UsageError, match="precision must be in"):
        Checker(built.program, precision=precision)


def test_two_initial_states_are_refused(tmp_path):
    path = tmp_path / "two_init.prism"
    path.write_text(
        CORRIDOR.replace("s : [0..3] init 0;", "s : [0..3];").replace('label "goal"', 'init s<=1 endinit\nlabel "goal"')
    )
    built = storm.build(path, {"pen": "0"})
    assert len(built.model.initial_states) == 2
    with pytest.raises(ModelError, match="2 initial states"):
        Checker(built.program).analyse(built.model, 0.5)


# -- certificate --------------------------------------------------------------------------------


def test_overlapping_intervals_agree():
    assert agree(Bounds(0.5, 0.4, 0.6), Bounds(0.55, 0.55, 0.55), 0.0)
    assert agree(Bounds(0.5, 0.4, 0.6), Bounds(0.65, 0.6, 0.7), 0.0)  # touching
    assert agree(Bounds(0.55, 0.55, 0.55), Bounds(0.5, 0.4, 0.6), 0.0)  # symmetric


def test_disjoint_intervals_disagree_beyond_the_slack():
    a, b = Bounds(1.0, 1.0, 1.0), Bounds(1.01, 1.01, 1.01)
    assert not agree(a, b, 1e-3) and not agree(b, a, 1e-3)
    assert agree(a, b, 2e-2) and agree(b, a, 2e-2)  # relative slack 0.02 * 1.01 covers the gap
    zero, tiny = Bounds.exact(0.0), Bounds.exact(1e-13)
    assert agree(zero, tiny, 0.0)  # within the absolute slack
    assert not agree(zero, Bounds.exact(1e-11), 0.0)
    assert agree(zero, Bounds.exact(1e-11), 0.0, abs_tol=1e-10)


def test_infinite_values_agree_only_with_the_same_infinity():
    inf, ninf = Bounds.exact(np.inf), Bounds.exact(-np.inf)
    assert agree(inf, inf, 0.0) and agree(ninf, ninf, 0.0)
    assert not agree(inf, Bounds(1e300, 1e300, 1e300), 1.0)
    assert not agree(Bounds.exact(5.0), inf, 1.0)
    assert not agree(inf, ninf, 1.0)


def test_certificate_ok_false_as_soon_as_one_check_fails():
    cert = Certificate()
    assert cert.ok and cert.failed == [] and cert.as_dict() == {"ok": True, "checks": []}
    one = Bounds.exact(1.0)
    cert.add("first", one, one, True, "same")
    cert.add("second", one, Bounds.exact(2.0), agree(one, Bounds.exact(2.0), ROUNDING), "differs")
    cert.add("third", one, one, 1, "truthy")
    assert not cert.ok and cert.failed == ["second"]
    d = cert.as_dict()
    assert d["ok"] is False and [c["ok"] for c in d["checks"]] == [True, False, True]
    assert d["checks"][1] == {
        "check": "second",
        "reported": one.as_dict(),
        "recomputed": Bounds.exact(2.0).as_dict(),
        "how": "differs",
        "ok": False,
    }


def test_extend_joins_certificates_without_changing_them():
    one = Bounds.exact(1.0)
    good, bad = Certificate(), Certificate()
    good.add("a", one, one, True, "x")
    bad.add("b", one, one, False, "y")
    both = good.extend(bad)
    assert [c["check"] for c in both.checks] == ["a", "b"] and both.failed == ["b"] and not both.ok
    assert good.ok and len(good.checks) == 1 and len(bad.checks) == 1
