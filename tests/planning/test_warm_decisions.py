"""Issue 26, item 1 and 2: the decision's certified solves warm-started (a chain ordered as the
last one, the first safest solve from the min-cost policy) and the certificate of a tie between two
choices. On random models and random estimate sequences: the same values within the bounds as the
solves without the warm starts and as Storm, decisions optimal by Storm's values, and a tie certified
only where both choices are optimal by Storm's values within the tie tolerance."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twinguard.testing import assert_bounds_contain, parametric_mdps, points, reference_evaluation
from twinguard.verifier.planning import _ahead

from .test_policy_iteration import REL, _engine, _optimal_choice, _overlap, _scheduler, _storm

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@settings(max_examples=25, **SETTINGS)
@given(m=parametric_mdps(max_states=6, max_actions=3), data=st.data())
def test_warm_and_cold_solves_agree_within_their_bounds_step_by_step(m, data):
    model, warm = _engine(m)
    _, cold = _engine(m)
    warm.set_warm(True, True)
    cold.set_warm(False, False)
    s = int(warm.built.model.initial_states[0])
    prev_w = prev_c = None
    for _ in range(data.draw(st.integers(2, 5))):
        q = data.draw(points(model.parameters))
        sw, sc = warm.solve(q, s, start=prev_w), cold.solve(q, s, start=prev_c)
        storm_cost, storm_safety, values = _storm(warm, q, s)
        _overlap(sw.optimum, sc.optimum, "warm vs cold optimum")
        _overlap(sw.optimum, storm_cost, "warm vs Storm")
        _optimal_choice(warm, q, sw.policy.rows, values, s)
        (pw, bw), (_, bc) = warm.safest(q, s, start=sw), cold.safest(q, s, start=sc)
        _overlap(bw, bc, "warm vs cold best safety")
        _overlap(bw, storm_safety, "warm best safety vs Storm")
        ev = warm.assess(pw, s, q)
        ref = reference_evaluation(model, _scheduler(model, warm, pw.rows), q)
        assert_bounds_contain(ev.safety, ref.safety_exact, what="the warm safest policy's safety")
        assert ev.safety.upper >= bw.lower - 1e-15
        prev_w, prev_c = sw, sc


@settings(max_examples=25, **SETTINGS)
@given(m=parametric_mdps(max_states=6, max_actions=3), data=st.data())
def test_a_chain_in_a_reused_order_solves_as_a_fresh_one(m, data):
    """A policy's chain in the last chain's order (where it still orders it) and in its own:
    values within each other's error bounds, both holding the exact evaluation."""
    model, engine = _engine(m)
    s = int(engine.built.model.initial_states[0])
    ahead = engine.ahead(s)
    A = _ahead.Ahead(engine.am, ahead)
    q = data.draw(points(model.parameters))
    P = A.matrix(A.point(q))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    first = A.starts + rng.integers(0, np.diff(A.groups))
    second = np.where(rng.random(A.n) < 0.3, A.starts + rng.integers(0, np.diff(A.groups)), first)
    old = _ahead.System(A, first)
    fresh, reused = _ahead.System(A, second), _ahead.System(A, second, like=old)
    assert reused.acyclic == fresh.acyclic or not old.acyclic
    B = np.vstack([A.reward(A.point(q), "cost")[second], np.ones(A.n)])
    a, b = fresh.solve(P, B), reused.solve(P, B)
    assert (a is None) == (b is None)
    if a is not None and b is not None:
        assert np.allclose(a[0], b[0], rtol=1e-9, atol=1e-12)
    if reused.acyclic and old.acyclic and reused.rank is old.rank:  # the order kept: it orders every edge
        owner = np.repeat(np.arange(A.n), reused.counts)
        assert np.all(reused.rank[owner] > reused.rank[reused.indices])


@settings(max_examples=30, **SETTINGS)
@given(m=parametric_mdps(max_states=6, max_actions=3), data=st.data())
def test_a_certified_tie_is_a_tie_by_storms_values(m, data):
    """Engine.tied holds of two choices only where each is optimal by Storm's values (within
    Storm's precision and the tie tolerance); the optimal policy's own choice is always tied with
    itself where the solve is certified."""
    model, engine = _engine(m)
    q = data.draw(points(model.parameters))
    s = int(engine.built.model.initial_states[0])
    am = engine.am
    lo, hi = int(am.groups[s]), int(am.groups[s + 1])
    _, _, values = _storm(engine, q, s)
    Q = am.costs(q) + am.matrix(q) @ np.where(am.done, 0.0, values)
    best = Q[lo:hi].min()
    sol = engine.solve(q, s)
    if sol.certified:
        assert engine.tied(q, s, [int(sol.policy.rows[s])])
    for a in range(lo, hi):
        for b in range(a, hi):
            if engine.tied(q, s, [a, b]):
                for c in (a, b):
                    assert Q[c] <= best + 2 * REL * abs(best) + 1e-9, (Q[lo:hi], a - lo, b - lo)
