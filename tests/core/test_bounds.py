"""The one verdict rule on sound bounds: holds when every value in [lower, upper] satisfies the
comparison, violated when none does, inconclusive otherwise."""

import dataclasses
from types import SimpleNamespace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from twinguard.verifier.core import VERDICTS, Bounds, compare, safety_clause, verdict_of

COMPARISONS = (">=", ">", "<=", "<")
SAT = {">=": lambda v, b: v >= b, ">": lambda v, b: v > b, "<=": lambda v, b: v <= b, "<": lambda v, b: v < b}


def _oracle(lower, upper, comparison, bound):
    """The verdict from the values of the interval: a dense sample of [lower, upper], endpoints
    included (every comparison is monotone in the value, so the endpoints decide)."""
    points = [lower, upper] + [min(upper, max(lower, lower + (upper - lower) * i / 16)) for i in range(1, 16)]
    ok = [SAT[comparison](v, bound) for v in points]
    return "holds" if all(ok) else ("violated" if not any(ok) else "inconclusive")


finite = st.floats(-2.0, 2.0, allow_nan=False)


@given(a=finite, b=finite, bound=finite, comparison=st.sampled_from(COMPARISONS))
def test_compare_equals_the_interval_rule(a, b, bound, comparison):
    lower, upper = min(a, b), max(a, b)
    assert compare(lower, upper, comparison, bound) == _oracle(lower, upper, comparison, bound)


@pytest.mark.parametrize(
    "comparison, lower, upper, bound, verdict",
    [
        # the bound on an endpoint: >= / <= include it, > / < do not
        (">=", 0.9, 0.95, 0.9, "holds"),
        (">", 0.9, 0.95, 0.9, "inconclusive"),
        (">", 0.8, 0.9, 0.9, "violated"),
        (">=", 0.8, 0.9, 0.9, "inconclusive"),
        ("<=", 0.8, 0.9, 0.9, "holds"),
        ("<", 0.8, 0.9, 0.9, "inconclusive"),
        ("<", 0.9, 0.95, 0.9, "violated"),
        ("<=", 0.9, 0.95, 0.9, "inconclusive"),
        # a point interval decides exactly
        (">=", 0.5, 0.5, 0.5, "holds"),
        (">", 0.5, 0.5, 0.5, "violated"),
        ("<", 0.5, 0.5, 0.5, "violated"),
        ("<=", 0.5, 0.5, 0.5, "holds"),
        # strictly inside the bounds: never decided
        (">=", 0.1, 0.9, 0.5, "inconclusive"),
        ("<=", 0.1, 0.9, 0.5, "inconclusive"),
    ],
)
def test_compare_at_the_edges(comparison, lower, upper, bound, verdict):
    assert compare(lower, upper, comparison, bound) == verdict


def test_compare_refuses_an_unknown_comparison():
    with pytest.raises(KeyError):
        compare(0.1, 0.2, "==", 0.1)


@given(a=st.floats(0, 1), b=st.floats(0, 1), threshold=st.floats(0, 1))
def test_verdict_of_is_compare_with_at_least(a, b, threshold):
    lo, hi = min(a, b), max(a, b)
    bounds = Bounds((lo + hi) / 2, lo, hi)
    expected = compare(lo, hi, ">=", threshold)
    assert verdict_of(bounds, threshold) == expected
    assert verdict_of(bounds.as_dict(), threshold) == expected
    assert expected in VERDICTS


def test_verdict_of_uses_the_bounds_not_the_value():
    # the point value meets the threshold, the lower bound does not: not decided
    assert verdict_of(Bounds(0.95, 0.94, 0.96), 0.95) == "inconclusive"
    assert verdict_of({"value": 0.5, "lower": 0.951, "upper": 0.99}, 0.95) == "holds"
    assert verdict_of({"value": 0.96, "lower": 0.90, "upper": 0.949}, 0.95) == "violated"


def test_bounds_of_an_object_with_bounds():
    b = Bounds.of(SimpleNamespace(value=0.5, lower=0.4, upper=0.7))
    assert (b.value, b.lower, b.upper) == (0.5, 0.4, 0.7)
    assert b.width == pytest.approx(0.3)


def test_bounds_of_a_number_or_a_value_without_bounds_is_exact():
    assert Bounds.of(0.25) == Bounds(0.25, 0.25, 0.25)
    assert Bounds.of(SimpleNamespace(value=3)) == Bounds(3.0, 3.0, 3.0)
    assert Bounds.of(SimpleNamespace(value=0.5, lower=None, upper=0.6)) == Bounds(0.5, 0.5, 0.6)
    assert Bounds.exact(2).width == 0.0


def test_bounds_of_always_contain_the_value():
    # bounds that miss the value are widened to hold it
    b = Bounds.of(SimpleNamespace(value=0.5, lower=0.6, upper=0.4))
    assert b.lower <= b.value <= b.upper
    assert (b.lower, b.upper) == (0.5, 0.5)


def test_bounds_round_trip_through_dicts_and_are_frozen():
    b = Bounds(0.5, 0.25, 0.75)
    assert b.as_dict() == {"value": 0.5, "lower": 0.25, "upper": 0.75}
    assert Bounds.of_dict(b.as_dict()) == b
    with pytest.raises(dataclasses.FrozenInstanceError):
        b.value = 1.0  # type: ignore[misc]


@pytest.mark.parametrize("verdict, rel", [("holds", ">="), ("violated", "<"), ("inconclusive", "straddles")])
def test_safety_clause_words(verdict, rel):
    line = safety_clause(verdict, {"lower": 0.123456789, "upper": 0.9}, 0.95)
    assert line == f"min-cost scheduler P[!crash U goal] in [0.123457, 0.900000] {rel} threshold 0.95"


def test_safety_clause_names_the_scheduler_and_refuses_an_unknown_verdict():
    assert safety_clause("holds", {"lower": 1, "upper": 1}, 1.0, what="safest scheduler").startswith(
        "safest scheduler P[!crash U goal] in [1.000000, 1.000000] >= threshold 1"
    )
    with pytest.raises(KeyError):
        safety_clause("computed", {"lower": 0, "upper": 1}, 0.5)
