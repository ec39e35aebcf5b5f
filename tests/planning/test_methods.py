"""``verify --method`` (issue 24, item 18): Storm's sound solution methods. Every method's value lies
within every other method's sound bounds (on a model with cycles, where the methods iterate, and on
a scenario); the unsound ones are refused with the reason, as is a method where it would not apply;
the API takes the option too."""

from __future__ import annotations

import itertools
from fractions import Fraction

import pytest
from click.testing import CliRunner

from tests.support import scenario_toml, valid
from twinguard import verify
from twinguard.verifier.cli import main
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.options import DEFAULT_METHOD, METHODS, UNSOUND_METHODS

# a gamble with cycles: from s=0 retry (a), or risk (b); s=1 may fall back to s=0
CYCLIC = """mdp
module m
  s : [0..3] init 0;
  [a] s=0 -> 0.5:(s'=0) + 0.3:(s'=1) + 0.2:(s'=2);
  [b] s=0 -> 0.85:(s'=1) + 0.15:(s'=3);
  [c] s=1 -> 0.6:(s'=0) + 0.3:(s'=2) + 0.1:(s'=3);
  [d] s=1 -> 0.9:(s'=1) + 0.05:(s'=2) + 0.05:(s'=3);
  [] s>=2 -> (s'=s);
endmodule
label "goal" = s=2;
label "crash" = s=3;
label "done" = s>=2;
rewards "cost"
  [a] true : 3;
  [b] true : 1;
  [c] true : 2;
  [d] true : 1;
endrewards
"""
KEYS = ("max_safety", "min_cost", "scheduler_safety", "scheduler_cost")
F = Fraction
# CYCLIC's choices written again, exactly: state -> action -> (successors, cost)
CHOICES = {
    0: {"a": ({0: F(1, 2), 1: F(3, 10), 2: F(1, 5)}, 3), "b": ({1: F(85, 100), 3: F(15, 100)}, 1)},
    1: {"c": ({0: F(6, 10), 2: F(3, 10), 3: F(1, 10)}, 2), "d": ({1: F(9, 10), 2: F(1, 20), 3: F(1, 20)}, 1)},
}


def _exact(policy: tuple[str, str], what: str) -> Fraction:
    """Safety (reach s=2) or cost from s=0 under a deterministic policy: a 2 x 2 system in fractions."""
    (p0, c0), (p1, c1) = CHOICES[0][policy[0]], CHOICES[1][policy[1]]
    r0, r1 = (p0.get(2, 0), p1.get(2, 0)) if what == "safety" else (F(c0), F(c1))
    a, b, c, d = 1 - p0.get(0, 0), -p0.get(1, 0), -p1.get(0, 0), 1 - p1.get(1, 0)
    return (r0 * d - b * r1) / (a * d - b * c)


POLICIES = list(itertools.product(CHOICES[0], CHOICES[1]))
EXACT = {
    "max_safety": max(_exact(p, "safety") for p in POLICIES),
    "min_cost": min(_exact(p, "cost") for p in POLICIES),
}


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def _results(target, tmp_path, method, *extra) -> dict:
    out = tmp_path / method
    r = run("verify", target, *extra, "--method", method, "--out", out, "--no-html", "--no-explain")
    assert r.exit_code in (0, 1, 3), r.output
    report = valid(out / "report.json")
    assert report.get("method") == (None if method == DEFAULT_METHOD else method)
    return report["results"]


@pytest.mark.parametrize("case", ["cyclic", "scenario"])
def test_every_method_lies_within_every_others_bounds(tmp_path, case):
    if case == "cyclic":
        target, extra = tmp_path / "cyclic.prism", ("--threshold", "0.5")
        target.write_text(CYCLIC)
    else:
        target = tmp_path / "tiny.toml"
        target.write_text(scenario_toml(width=3, height=3, failure_level=3, no_fly=((1, 1),), failure_cost=200))
        extra = ("--q-gen", "0.05", "--q-agg", "0.2")
    results = {m: _results(target, tmp_path, m, *extra) for m in METHODS}
    for a, b in itertools.permutations(METHODS, 2):
        for key in KEYS:
            mine, other = results[a][key], results[b][key]
            assert other["lower"] <= mine["value"] <= other["upper"], (a, b, key, mine, other)
    if case == "cyclic":  # the methods iterate here; the exact values lie within every method's bounds
        assert 0 < EXACT["max_safety"] < 1
        for method, key in itertools.product(METHODS, EXACT):
            got = results[method][key]
            assert got["lower"] <= EXACT[key] <= got["upper"], (method, key, got, EXACT[key])


@pytest.mark.parametrize("method", sorted(UNSOUND_METHODS))
def test_an_unsound_method_is_refused_with_the_reason(tmp_path, method):
    r = run("verify", "--q-gen", "0.05", "--q-agg", "0.2", "--method", method, "--out", tmp_path / "o")
    assert r.exit_code == 2 and f"--method {method} is refused: " in r.output and "Traceback" not in r.output
    assert UNSOUND_METHODS[method][:30] in r.output
    assert not (tmp_path / "o" / "report.json").exists()


def test_a_method_where_its_solver_does_not_run_is_refused(tmp_path):
    r = run("verify", "--mode", "constrained", "--method", "interval-iteration", "--out", tmp_path / "o")
    assert r.exit_code == 2 and "--mode constrained" in r.output and "solvers of its own" in r.output, r.output
    r = run("verify", "--estimator", "robust", "--method", "optimistic-value-iteration", "--out", tmp_path / "r")
    assert r.exit_code == 2 and "--estimator robust" in r.output, r.output


def test_the_api_takes_the_method(tmp_path):
    target = tmp_path / "cyclic.prism"
    target.write_text(CYCLIC)
    report = verify(target, threshold=0.5, method="interval-iteration").to_json()
    cli = _results(target, tmp_path, "interval-iteration", "--threshold", "0.5")
    assert report["method"] == "interval-iteration"
    assert report["results"]["max_safety"] == pytest.approx(cli["max_safety"])
    with pytest.raises(UsageError, match="policy-iteration is refused"):
        verify(target, threshold=0.5, method="policy-iteration")
    with pytest.raises(UsageError, match="unknown --method"):
        verify(target, threshold=0.5, method="bisection")


def test_why_sound_value_iteration_is_refused(tmp_path):
    """The measurement behind the refusal, on Storm itself: its sound value iteration's bounds of
    R{"cost"}min on CYCLIC leave out the exact value (they lie above it), where the sound default's
    contain it. When a Storm release fixes this, this test fails and the method can be offered."""
    import stormpy

    from twinguard.verifier import storm

    path = tmp_path / "cyclic.prism"
    path.write_text(CYCLIC)
    query = 'R{"cost"}min=? [ F "done" ]'
    built = storm.build(path, properties=[query])
    env = storm.sound_environment()
    default = stormpy.model_checking(built.model, storm.parse_property(query, built.program), environment=env)[0]
    env.solver().min_max().method = type(env.solver().min_max().method).SOUND_VALUE_ITERATION
    svi = stormpy.model_checking(built.model, storm.parse_property(query, built.program), environment=env)[0]
    assert float(default.lower) <= EXACT["min_cost"] <= float(default.upper)
    assert not float(svi.lower) <= EXACT["min_cost"] <= float(svi.upper), (svi, float(EXACT["min_cost"]))
