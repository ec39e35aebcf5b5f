"""The reference's own solver (twinguard.verifier.testing.chain) on chains whose values are known in
closed form, and on random chains: the exact value solves the chain's equations exactly, the float
solve's rigorous bounds contain it, graph facts (0, 1, infinity) are exact."""

import math
from fractions import Fraction

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twinguard.verifier.testing.chain import expected_reward, reach_probability

F = Fraction


def ruin(n: int, p: Fraction) -> list[dict[int, Fraction]]:
    """The gambler's ruin on 0..n: up with p, down with 1 - p; 0 and n absorbing (empty rows)."""
    return [{}] + [{i + 1: p, i - 1: 1 - p} for i in range(1, n)] + [{}]


@pytest.mark.parametrize("method", ["exact", "float"])
def test_the_gamblers_ruin_has_its_closed_form(method):
    n, p = 6, F(2, 5)
    r = (1 - p) / p
    for i in range(n + 1):
        want = (1 - r**i) / (1 - r**n)
        got = reach_probability(ruin(n, p), {n}, {0}, i, method=method)
        if method == "exact":
            assert got.exact == want and got.method == "exact"
        assert got.bounds.lower <= want <= got.bounds.upper
        # expected duration of the game, i (n - i) at p = 1/2; here with reward 1 per step
        steps = expected_reward(ruin(n, F(1, 2)), [F(1)] * (n + 1), {0, n}, i, method=method)
        assert steps.bounds.lower <= i * (n - i) <= steps.bounds.upper


def test_graph_facts_are_exact():
    # 0 -> 1 (goal) or 2 (a trap that loops for ever); 3 -> goal surely, through a loop
    rows = [{1: F(1, 3), 2: F(2, 3)}, {}, {2: F(1)}, {3: F(1, 2), 1: F(1, 2)}]
    assert reach_probability(rows, {1}, set(), 2).exact == 0
    assert reach_probability(rows, {1}, set(), 3).exact == 1
    assert reach_probability(rows, {1}, set(), 3, method="float").bounds.lower == 1.0  # by the graph, not the solve
    inf = expected_reward(rows, [F(1)] * 4, {1}, 0)
    assert inf.bounds.value == inf.bounds.lower == math.inf and inf.exact is None
    assert expected_reward(rows, [F(5)] * 4, {1}, 3).exact == 10
    # a goal that is also to be avoided counts as reached
    assert reach_probability(rows, {1}, {1, 2}, 1).exact == 1


@st.composite
def chains(draw):
    """A random chain of up to 12 states with random rational rows; the last two are absorbing."""
    n = draw(st.integers(3, 12))
    rows = []
    for _ in range(n - 2):
        succ = draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=4, unique=True))
        w = [draw(st.integers(1, 9)) for _ in succ]
        rows.append({t: F(k, sum(w)) for t, k in zip(succ, w)})
    rewards = [F(draw(st.integers(0, 9))) for _ in range(n)]
    return rows + [{}, {}], rewards


@settings(max_examples=60, deadline=None)
@given(c=chains(), start=st.integers(0, 11))
def test_the_exact_value_solves_the_chain_and_the_float_bounds_contain_it(c, start):
    rows, rewards = c
    n = len(rows)
    start %= n
    goal, crash = {n - 2}, {n - 1}
    values = [reach_probability(rows, goal, crash, s, method="exact").exact for s in range(n)]
    for s in range(n - 2):  # x_s = sum_t P_st x_t exactly, at every state (those the graph analysis fixed too)
        assert values[s] == sum(p * values[t] for t, p in rows[s].items())
    f = reach_probability(rows, goal, crash, start, method="float").bounds
    assert f.lower <= values[start] <= f.upper and 0 <= f.lower and f.upper <= 1
    assert f.upper - f.lower <= 1e-9
    done = goal | crash
    costs = [expected_reward(rows, rewards, done, s, method="exact") for s in range(n)]
    for s in range(n - 2):
        if costs[s].exact is not None:
            assert costs[s].exact == rewards[s] + sum(p * costs[t].exact for t, p in rows[s].items())
    g = expected_reward(rows, rewards, done, start, method="float")
    e = costs[start]
    if e.exact is None:
        assert g.bounds.value == math.inf
    else:
        assert g.bounds.lower <= e.exact <= g.bounds.upper


def test_an_unknown_method_is_refused():
    with pytest.raises(ValueError, match="method must be one of auto, exact, float"):
        reach_probability(ruin(3, F(1, 2)), {3}, {0}, 1, method="fast")
