"""The shield's numbers, checked in exact rational arithmetic: every Q_L it reports is at most the
exact expected L after the action (at the point, and at every corner of a box), its L is inductive
(some action keeps Q_L >= L at every decision state ahead), and -- on small acyclic models, where
the product of the model with the budget rule is finite -- the worst case over *all* pilots of the
shielded system reaches the goal with probability >= p, computed exactly. The budget rule is the
monitor's own (twinguard.verifier.monitor.shield)."""

from __future__ import annotations

import functools
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.support import scenario_toml
from twinguard.generator import parse_scenario, write_model
from twinguard.testing import parametric_mdps
from twinguard.verifier import storm
from twinguard.verifier.monitor.shield import carried
from twinguard.verifier.planning import Checker
from twinguard.verifier.planning._robust_box import Box, point_box
from twinguard.verifier.planning.engine import Engine
from twinguard.verifier.planning.shield_values import FloorArrays, point_floor
from twinguard.verifier.testing.generated import Choice, GeneratedMDP


def _engine(path):
    built = storm.build(path, stochastic_by_construction=True)
    checker = Checker(built.program)
    engine = Engine(built, checker, stopping=checker.stops(built.instantiate(built.probe())))
    return built, engine


def _rows(built, engine):
    """Per global row of the affine model: its state and action, and its exact entries at q as a
    function of the parameter values (the affine model's numbers read as rationals)."""
    am = engine.am
    names = storm.export_arrays(built.instantiate(built.probe(), keep_structure=True))
    actions = [names.action_of(c) for c in range(len(am.indptr) - 1)]
    return am, actions


def _exact_rows(am, q: dict[str, float]) -> list[list[tuple[int, Fraction]]]:
    values = [Fraction(q[n]) for n in am.parameters]
    out = []
    for r in range(len(am.indptr) - 1):
        row = []
        for e in range(am.indptr[r], am.indptr[r + 1]):
            k = int(am.param[e])
            row.append(
                (int(am.indices[e]), Fraction(am.const[e]) + (Fraction(am.coef[e]) * values[k] if k >= 0 else 0))
            )
        out.append(row)
    return out


def _exact_q(rows, V: list[Fraction], r: int) -> Fraction:
    return sum((p * V[j] for j, p in rows[r]), Fraction(0))


def _check_sound_and_inductive(am, arrays, floor, box: Box):
    """Every decision row's Q is at most its exact value at every corner of the box, L is inductive
    and 0 <= L <= 1 with L = 1 at goal and 0 at crash."""
    L = [Fraction(float(x)) for x in floor.lower]
    assert all(0 <= x <= 1 for x in L)
    assert all(L[s] == 1 for s in np.flatnonzero(am.goal))
    assert all(L[s] == 0 for s in np.flatnonzero(am.crash & ~am.goal))
    corners = [_exact_rows(am, c) for c in box.corners()]
    deciding = np.flatnonzero(floor.ahead & arrays.deciding)
    for s in deciding:
        rows = range(am.groups[s], am.groups[s + 1])
        for r in rows:
            assert Fraction(float(floor.q[r])) <= min(_exact_q(c, L, r) for c in corners), (s, r)
        assert L[s] <= max(Fraction(float(floor.q[r])) for r in rows), s


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mdp=parametric_mdps(max_states=5, max_actions=3), t=st.floats(0.05, 0.95))
def test_the_floor_is_sound_and_inductive_exactly(tmp_path_factory, mdp, t):
    built, engine = _engine(mdp.write(tmp_path_factory.mktemp("floor")))
    q = {n: t for n in built.parameters}
    arrays = FloorArrays(engine.am, np.zeros(engine.am.n_states, dtype=bool))
    floor = point_floor(arrays, engine, q, storm.initial_state(built.model, what="a test"))
    _check_sound_and_inductive(engine.am, arrays, floor, point_box(q))
    best = engine.safest(q, floor.state)[1]
    assert floor.at(floor.state) <= best.upper and floor.at(floor.state) >= best.lower - 1e-9


def test_the_floor_looks_through_the_wear_sub_step_soundly(tmp_path):
    """On the UAV model a manoeuvre passes through an intermediate state: its Q is at most the exact
    expected L at the decision state the whole manoeuvre ends in."""
    s = parse_scenario(
        scenario_toml(width=4, height=3, targets=((3, 2),), no_fly=((1, 1),), failure_level=3), str(tmp_path / "t.toml")
    )
    prism, _ = write_model(s, tmp_path)
    built, engine = _engine(prism)
    am = engine.am
    names = storm.export_arrays(built.instantiate(built.probe(), keep_structure=True))
    wear = np.array([names.action_of(c) == "wear" for c in range(len(am.indptr) - 1)])
    inter = np.logical_and.reduceat(wear, am.groups[:-1]) & ~am.done
    assert inter.any()
    q = {"q_gen": 0.11, "q_agg": 0.27}
    arrays = FloorArrays(am, inter)
    floor = point_floor(arrays, engine, q, storm.initial_state(built.model, what="a test"))
    L = [Fraction(float(x)) for x in floor.lower]
    exact = _exact_rows(am, q)
    through = list(L)  # the exact expected L after an intermediate state's own step
    for w in np.flatnonzero(inter):
        through[w] = _exact_q(exact, L, int(am.groups[w]))
    for s_ in np.flatnonzero(floor.ahead & arrays.deciding):
        rows = range(am.groups[s_], am.groups[s_ + 1])
        for r in rows:
            assert Fraction(float(floor.q[r])) <= _exact_q(exact, through, r)
        assert L[s_] <= max(Fraction(float(floor.q[r])) for r in rows)


def test_over_a_box_every_q_is_below_each_corners_exact_value(tmp_path):
    from twinguard.verifier.planning.robust import RobustPlanner
    from twinguard.verifier.planning.shield_values import box_floor

    s = parse_scenario(scenario_toml(width=3, height=3, targets=((2, 2),), failure_level=3), str(tmp_path / "t.toml"))
    prism, _ = write_model(s, tmp_path)
    built, engine = _engine(prism)
    am = engine.am
    names = storm.export_arrays(built.instantiate(built.probe(), keep_structure=True))
    wear = np.array([names.action_of(c) == "wear" for c in range(len(am.indptr) - 1)])
    inter = np.logical_and.reduceat(wear, am.groups[:-1]) & ~am.done
    planner = RobustPlanner(built, engine.checker, stopping=engine.stopping)
    box = Box(parameters={"q_gen": (0.02, 0.09), "q_agg": (0.05, 0.3)})
    arrays = FloorArrays(am, np.zeros(am.n_states, dtype=bool))  # no look-through: rows as they are
    floor = box_floor(arrays, engine, planner, box, storm.initial_state(built.model, what="a test"))
    _check_sound_and_inductive(am, arrays, floor, box)
    assert inter.any()  # the robust floor with look-through is the monitor's (tests/monitor)


# -- the worst case over all pilots, exactly -----------------------------------------------------


def _forward(draw, ahead: list[int], must: int) -> tuple[tuple[int, Fraction], ...]:
    chosen = sorted(set(draw(st.lists(st.sampled_from(ahead), min_size=1, max_size=3))) | {must})
    w = [draw(st.integers(1, 5)) for _ in chosen]
    return tuple((t, Fraction(x, sum(w))) for t, x in zip(chosen, w))


@st.composite
def acyclic_mdps(draw) -> GeneratedMDP:
    """Small parametric MDPs whose every transition moves up the state order (so the budget takes
    finitely many values), each state with one to three actions."""
    n = draw(st.integers(1, 4))
    goal, crash = n, n + 1
    rows = []
    for s in range(n):
        ahead = list(range(s + 1, n + 2))
        choices = []
        for k in range(draw(st.integers(1, 3))):
            must = goal if (k == 0 and s == n - 1) else ahead[0]
            low = _forward(draw, ahead, must)
            parameter = draw(st.sampled_from([None, "p"]))
            high = _forward(draw, ahead, must) if parameter else low
            choices.append(Choice(f"a{k}", draw(st.integers(0, 9)), low, high, parameter))
        rows.append(tuple(choices))
    mdp = GeneratedMDP(tuple(rows), True)
    if not mdp.parameters:  # the first choice of the first state depends on p
        c = rows[0][0]
        rows[0] = (
            Choice(c.action, c.cost, c.low, ((crash, Fraction(1)),), "p"),  # low is never a sure crash
            *rows[0][1:],
        )
        mdp = GeneratedMDP(tuple(rows), True)
    return mdp


def _worst_case(am, floor, exact, s0: int, p: float) -> Fraction:
    """The least probability of goal over every pilot the shield lets through from (s0, p): at each
    (state, budget) the worst allowed action, the budget carried by the rule, exact probabilities."""

    @functools.cache
    def worst(s: int, b: float) -> Fraction:
        if am.goal[s]:
            return Fraction(1)
        if am.done[s]:
            return Fraction(0)
        rows = range(am.groups[s], am.groups[s + 1])
        allowed = [r for r in rows if float(floor.q[r]) >= b]
        assert allowed, f"no allowed action at state {s} with budget {b}: the floor is not inductive"
        return min(
            sum((pr * worst(j, carried(b, float(floor.q[r]), floor.at(j))) for j, pr in exact[r]), Fraction(0))
            for r in allowed
        )

    return worst(s0, p)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mdp=acyclic_mdps(), t=st.floats(0.05, 0.95), share=st.sampled_from([1.0, 0.95, 0.6, 0.2]))
def test_every_pilot_the_shield_lets_through_reaches_p(tmp_path_factory, mdp, t, share):
    built, engine = _engine(mdp.write(tmp_path_factory.mktemp("worst")))
    q = {n: t for n in built.parameters}
    arrays = FloorArrays(engine.am, np.zeros(engine.am.n_states, dtype=bool))
    s0 = storm.initial_state(built.model, what="a test")
    floor = point_floor(arrays, engine, q, s0)
    p = floor.at(s0) * share  # any threshold the start can promise
    assert _worst_case(engine.am, floor, _exact_rows(engine.am, q), s0, p) >= Fraction(p)


def test_the_rule_can_block_a_planner_that_spends_its_slack_unevenly(tmp_path):
    """The documented limit (README "Guarantees and limits"): the budget is shared out in proportion
    to L, so a planner whose policy is riskier on one branch and safer on the other (its own safety
    >= p from the start and from where it takes the risk) can find its risky action blocked."""

    def fixed(*dist):
        return tuple((t, Fraction(x)) for t, x in dist)

    go = Choice("go", 0, fixed((1, "3/4"), (2, "1/4")), fixed((1, "1/4"), (2, "3/4")), "p")  # 1/2 each at p = 1/2
    risky = Choice("risky", 0, fixed((3, "93/100"), (4, "7/100")), fixed((3, "93/100"), (4, "7/100")))
    safe = Choice("safe", 9, fixed((3, 1)), fixed((3, 1)))
    only = Choice("only", 0, fixed((3, "9/10"), (4, "1/10")), fixed((3, "9/10"), (4, "1/10")))
    built, engine = _engine(GeneratedMDP(((go,), (risky, safe), (only,)), True).write(tmp_path))
    q, p = {"p": 0.5}, 0.9
    init, at_a = storm.initial_state(built.model, what="a test"), built.state_index({"s": 1})
    plan = engine.solve(q, init)
    assert engine.assess(plan.policy, init, q).safety.lower >= p  # 0.915 from the start
    row = plan.policy.choice(at_a)
    assert row == int(engine.am.groups[at_a])  # at A the cheap plan flies "risky" ...
    assert engine.assess(plan.policy, at_a, q).safety.lower >= p  # ... certified 0.93 >= p from there
    floor = point_floor(FloorArrays(engine.am, np.zeros(engine.am.n_states, dtype=bool)), engine, q, init)
    assert floor.q_of(row) == pytest.approx(0.93)
    budget = carried(p, floor.q_of(int(engine.am.groups[init])), floor.at(at_a))
    assert budget == pytest.approx(0.9 / 0.95) and budget > floor.q_of(row)  # yet the shield blocks it
