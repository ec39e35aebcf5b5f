"""Nested P/R operators are settled soundly (issue 24, item 2): Storm decides an inner bound on its
approximate value, so ``P>=0.9 [F Pmax<=0.5 [F "a"]]`` with the inner value exactly 1/2 came out
VIOLATED with bounds that exclude the true value 1. Every answer here is judged against Storm's
exact engine (rational arithmetic) on the same program."""

from __future__ import annotations

from fractions import Fraction

import pytest
import stormpy
from click.testing import CliRunner

from twinguard.verifier import storm
from twinguard.verifier.cli import main
from twinguard.verifier.core.bounds import compare
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.storm import _nested

# from s=0, 3 and 4 every scheduler reaches "a" with probability exactly 1/2 (a cycle that value
# iteration only approaches); s=1 is "a", s=2 a sink
HALF = """mdp
module m
  s : [0..4] init 0;
  [a] s=0 -> 0.2:(s'=1) + 0.2:(s'=2) + 0.6:(s'=3);
  [b] s=0 -> 0.1:(s'=1) + 0.3:(s'=2) + 0.6:(s'=3);
  [a] s=3 -> 0.2:(s'=1) + 0.2:(s'=2) + 0.6:(s'=4);
  [a] s=4 -> 0.2:(s'=1) + 0.2:(s'=2) + 0.6:(s'=0);
  [b] s=1 | s=2 -> true;
endmodule
label "a" = s=1;
"""
ISSUE = 'P>=0.9 [F Pmax<=0.5 [F "a"]]'


def exact(path, text: str) -> dict[int, Fraction]:
    """Storm's exact engine: the property (as twinguard checks it) at each initial state."""
    prog = stormpy.parse_prism_program(str(path))
    prop = stormpy.parse_properties(text, prog)[0]
    model = stormpy.build_model[stormpy.Rational](prog, [prop])
    r = stormpy.model_checking(model, prop, environment=stormpy.environments.exact())
    return {int(s): Fraction(str(r.get_value(s))) for s in model.initial_states}


@pytest.fixture
def half(tmp_path):
    path = tmp_path / "half.prism"
    path.write_text(HALF)
    return path


def check(path, text: str):
    built = storm.build(path, properties=(text,))
    up = storm.prepare_property(text, built.properties[text])
    per_state = storm.check_user_property(built.model, up, storm.sound_environment(1e-6), built.program)
    ((state, b),) = per_state.items()
    return up, b


def test_storm_alone_decides_the_issue_example_wrongly(half):
    # the failure this fixes: Storm's own answer excludes the exact value 1 (its inner 1/2 is "above" 1/2)
    built = storm.build(half, properties=(ISSUE,))
    up = storm.prepare_property(ISSUE, built.properties[ISSUE])
    r = stormpy.model_checking(built.model, up.formula, environment=storm.sound_environment(1e-6))
    b = r[built.model.initial_states[0]]
    assert exact(half, str(up.formula)) == {0: 1}
    assert b.upper < 1.0  # Storm's "sound" bounds exclude the true value


def test_small_models_are_decided_exactly(half):
    up, b = check(half, ISSUE)
    assert b.lower <= 1.0 <= b.upper and b.value == 1.0
    assert compare(b.lower, b.upper, up.comparison, up.bound) == "holds"


@pytest.fixture
def no_exact(monkeypatch):
    monkeypatch.setattr(_nested, "EXACT_MAX_STATES", 0)


@pytest.mark.usefixtures("no_exact")
def test_an_undecided_inner_bound_makes_the_outer_result_inconclusive(half):
    up, b = check(half, ISSUE)
    assert b.lower <= 1.0 <= b.upper  # the true value is inside
    assert b.lower <= 0.5  # ... and so is what the other side of the inner bound would give
    assert compare(b.lower, b.upper, up.comparison, up.bound) == "inconclusive"


@pytest.mark.usefixtures("no_exact")
@pytest.mark.parametrize(
    "text",
    [
        'Pmax=? [F Pmax<0.6 [F "a"]]',  # decided at every state: one check
        'Pmin=? [F !(Pmax<=0.5 [F "a"])]',  # under a negation
        'Pmin=? [F !(Pmax<=0.5 [F "a"] | P>0 [X "a"])]',  # with a qualitative inner bound
        'Pmax=? [F P>=1 [F Pmax<=0.5 [F "a"]]]',  # three levels
        'Pmax=? [X (Pmax>=0.5 [F "a"] & Pmin<=0.5 [F "a"])]',  # two undecided siblings
        'Pmax=? [!"a" U<=3 Pmax<=0.25 [X "a"]]',
    ],
)
def test_bounds_hold_the_exact_value(half, text):
    up, b = check(half, text)
    (v,) = exact(half, str(up.formula)).values()
    assert Fraction(b.lower) <= v <= Fraction(b.upper), (text, b, v)


def test_a_decided_nested_property_is_what_storm_says(half):
    text = 'Pmax=? [F Pmax<0.6 [F "a"]]'
    up, b = check(half, text)
    built = storm.build(half, properties=(text,))
    direct = stormpy.model_checking(built.model, up.formula, environment=storm.sound_environment(1e-6))
    assert b.value == direct[built.model.initial_states[0]].value == 1.0


def test_other_nested_operators_are_refused(half):
    with pytest.raises(UsageError, match="a nested LRA operator is not supported"):
        check(half, 'Pmax=? [F LRAmax>0.5 ["a"]]')


def test_several_initial_states_with_a_nested_property(tmp_path):
    path = tmp_path / "two.prism"
    path.write_text(
        HALF.replace("s : [0..4] init 0;", "s : [0..4];").replace("endmodule", "endmodule\ninit s=0 | s=2 endinit")
    )
    text = 'Pmax=? [F Pmax<=0.5 [F "a"]]'
    built = storm.build(path, properties=(text,))
    up = storm.prepare_property(text, built.properties[text])
    per_state = storm.check_user_property(built.model, up, storm.sound_environment(1e-6), built.program)
    want = exact(path, str(up.formula))
    assert set(per_state) == set(want) and len(want) == 2
    for s, b in per_state.items():
        assert Fraction(b.lower) <= want[s] <= Fraction(b.upper)


def test_verify_holds_on_the_issue_example(half, tmp_path):
    r = CliRunner().invoke(main, ["verify", str(half), "--property", ISSUE, "--out", str(tmp_path / "o"), "--no-html"])
    assert r.exit_code == 0, r.output  # was 1: VIOLATED
    assert f"{ISSUE}: 1  [1, 1] -> holds" in r.stdout
