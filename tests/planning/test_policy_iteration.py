"""The engine's certified solves without Storm (policy iteration with a Bellman certificate),
re-checked independently: on random stopping MDPs (twinguard.testing's strategies) and random
sequences of estimates, the optimum's bounds hold Storm's sound value, the policy found is optimal
by Storm's values (the same decisions up to ties), a warm-started chain of solves agrees with cold
ones, a policy's bounds hold the reference evaluation (exact, without Storm's solvers), and the
certificate never returns a lower bound above the optimum, whatever candidate it is handed."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twinguard.testing import assert_bounds_contain, parametric_mdps, points, reference_evaluation, reference_model
from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.planning import Checker, _ahead
from twinguard.verifier.planning._bellman import certify_optimum
from twinguard.verifier.planning.engine import Engine
from twinguard.verifier.planning.policy_iteration import evaluate, iterate, local_rows

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
REL = 1e-6  # Storm's precision (the checker's default): its values are this close to the optimum


def _engine(m):
    model = reference_model(m)
    built = model.built
    checker = Checker(built.program)
    mid = built.instantiate({p: 0.5 for p in built.parameters})
    return model, Engine(built, checker, stopping=checker.stops(mid))


def _storm(engine, q, state):
    """Storm's sound min cost and best safety at ``state``, and its min-cost values everywhere."""
    mdp = engine.built.instantiate(q, valuations=False)
    cost, cb = storm.value_vectors(
        mdp, engine.checker.properties["min_cost"], engine.checker.env, at=state, what="min cost"
    )
    mdp0 = storm.with_initial_state(mdp, state)
    safety = engine.checker.safety(mdp0, dtmc=False, stopping=True)
    return cb, safety, cost


def _overlap(a: Bounds, b: Bounds, what: str) -> None:
    assert a.lower <= b.upper * (1 + 1e-12) + 1e-12 and b.lower <= a.upper * (1 + 1e-12) + 1e-12, (what, a, b)


def _optimal_choice(engine, q, rows, values, state) -> None:
    """The policy's row at ``state`` is a minimal one by Storm's values (within Storm's precision)."""
    am = engine.am
    Q = am.costs(q) + am.matrix(q) @ np.where(am.done, 0.0, values)
    lo, hi = am.groups[state], am.groups[state + 1]
    best = Q[lo:hi].min()
    assert Q[rows[state]] <= best + REL * abs(best) + 1e-9, (Q[lo:hi], rows[state] - lo)


def _scheduler(model, engine, rows):
    """The policy as a function of the valuation (twinguard.testing's scheduler form)."""
    arrays = storm.export_arrays(engine.built.instantiate({p: 0.5 for p in engine.built.parameters}))
    table = engine.built.state_table()
    index = {tuple(int(v) for v in row): i for i, row in enumerate(table)}
    return lambda valuation: arrays.action_of(int(rows[index[tuple(valuation[v] for v in model.variables)]]))


@settings(max_examples=30, **SETTINGS)
@given(m=parametric_mdps(max_states=6, max_actions=3), data=st.data())
def test_a_certified_solve_holds_storms_optimum_and_is_optimal(m, data):
    model, engine = _engine(m)
    assert engine.certifying
    q = data.draw(points(model.parameters))
    s = int(engine.built.model.initial_states[0])
    sol = engine.solve(q, s)
    storm_cost, storm_safety, values = _storm(engine, q, s)
    # certified, or (a row tied with the policy's that takes longer, which the certificate cannot
    # tell from a better one) Storm's solution: sound either way
    assert sol.certified == (engine.stats["certified"] == 1)
    _overlap(sol.optimum, storm_cost, "the optimum")
    assert sol.optimum.lower <= sol.optimum.value <= sol.optimum.upper
    _optimal_choice(engine, q, sol.policy.rows, values, s)
    # the policy's own bounds hold the reference evaluation of its chain (exact, no Storm solver)
    ev = engine.assess(sol.policy, s, q)
    ref = reference_evaluation(model, _scheduler(model, engine, sol.policy.rows), q)
    assert_bounds_contain(ev.cost, ref.cost_exact, what="the min-cost policy's cost")
    assert_bounds_contain(ev.safety, ref.safety_exact, what="the min-cost policy's safety")
    if sol.certified:
        assert ev.cost.upper == sol.optimum.upper
    # the safest policy: its safety's bounds hold the reference, the best safety Storm's Pmax
    safest, best = engine.safest(q, s, start=sol)
    _overlap(best, storm_safety, "the best safety")
    sev = engine.assess(safest, s, q)
    ref = reference_evaluation(model, _scheduler(model, engine, safest.rows), q)
    assert_bounds_contain(sev.safety, ref.safety_exact, what="the safest policy's safety")
    assert sev.safety.upper >= best.lower - 1e-15  # it attains the best safety, within the bounds
    if engine.stats["safest_certified"]:
        # the best safety's lower bound is the safest policy's own, but where Storm's graph check
        # proves safety 1 exactly (a fact of the graph, which the policy's numeric bounds approach
        # within their rounding allowance)
        if not best.lower == best.upper == 1.0:
            assert sev.safety.lower >= best.lower
        assert sev.safety.upper <= best.upper * (1 + 1e-12) + 1e-15
        assert np.array_equal(sol.safest_rows, safest.rows)  # the chain carries it to the next solve


@settings(max_examples=20, **SETTINGS)
@given(m=parametric_mdps(max_states=6, max_actions=3), data=st.data())
def test_a_warm_started_chain_agrees_with_cold_solves_and_storm(m, data):
    """A sequence of estimates solved as a mission solves them (each from the one before) and each
    solved cold (from Storm's values): the same optimum within the bounds, optimal decisions."""
    model, engine = _engine(m)
    s = int(engine.built.model.initial_states[0])
    previous = None
    for _ in range(data.draw(st.integers(2, 5))):
        q = data.draw(points(model.parameters))
        warm = engine.solve(q, s, start=previous)
        cold = engine.solve(q, s)
        storm_cost, _, values = _storm(engine, q, s)
        for sol, what in ((warm, "warm"), (cold, "cold")):
            _overlap(sol.optimum, storm_cost, what)
            _optimal_choice(engine, q, sol.policy.rows, values, s)
        _overlap(warm.optimum, cold.optimum, "warm vs cold")
        previous = warm


@settings(max_examples=30, **SETTINGS)
@given(m=parametric_mdps(max_states=6, max_actions=3), data=st.data())
def test_the_certificate_never_bounds_above_the_optimum(m, data):
    """Whatever values the certificate is handed (a random policy's, scaled, perturbed), a lower
    bound it returns is below Storm's sound upper bound of the optimum at every state ahead."""
    model, engine = _engine(m)
    q = data.draw(points(model.parameters))
    s = int(engine.built.model.initial_states[0])
    ahead = engine.ahead(s)
    A = _ahead.Ahead(engine.am, ahead)
    qv = A.point(q)
    P, rewards = A.matrix(qv), (A.reward(qv, "cost"), A.reward(qv, "unsafe"))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    sel = A.starts + (rng.random(A.n) * np.diff(A.groups)).astype(np.int64)
    pv = evaluate(A, P, rewards, sel)
    assert pv is not None
    pv.x[0] *= data.draw(st.sampled_from([1.0, 0.5, 1.5, 3.0]))
    pv.x[0] += rng.random(A.n) * data.draw(st.sampled_from([0.0, 1.0, 100.0]))
    Q = rewards[0] + P @ pv.x[0]
    lower = certify_optimum(A, P, pv, 0, Q)
    mdp = engine.built.instantiate(q, valuations=False)
    for i, state in enumerate(A.states):
        if lower is None:
            break
        b = storm.value(
            storm.with_initial_state(mdp, int(state)),
            engine.checker.properties["min_cost"],
            engine.checker.env,
            what="min cost",
        )
        assert lower[i] <= b.upper, (state, lower[i], b)


@settings(max_examples=25, **SETTINGS)
@given(m=parametric_mdps(max_states=6, max_actions=3), data=st.data())
def test_a_policys_values_hold_the_reference_evaluation(m, data):
    """A random policy's values on all the states ahead: at every state their bounds hold the
    exact reference evaluation of its chain (cyclic policies included)."""
    model, engine = _engine(m)
    q = data.draw(points(model.parameters))
    s = int(engine.built.model.initial_states[0])
    A = _ahead.Ahead(engine.am, engine.ahead(s))
    qv = A.point(q)
    P, rewards = A.matrix(qv), (A.reward(qv, "cost"), A.reward(qv, "unsafe"))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    sel = A.starts + (rng.random(A.n) * np.diff(A.groups)).astype(np.int64)
    pv = evaluate(A, P, rewards, sel)
    rows = engine.am.groups[:-1].copy()
    rows[A.states] = A.rows[sel]
    sched = _scheduler(model, engine, rows)
    for state in A.states:
        start = dict(zip(model.variables, (int(v) for v in engine.built.state_table()[state])))
        ref = reference_evaluation(model, sched, q, from_state=start)
        assert_bounds_contain(pv.cost_at(int(state)), ref.cost_exact, what=f"cost at {start}")
        assert_bounds_contain(pv.safety_at(int(state)), ref.safety_exact, what=f"safety at {start}")


@settings(max_examples=10, **SETTINGS)
@given(m=parametric_mdps(max_states=6, max_actions=3), data=st.data())
def test_iteration_from_any_policy_reaches_an_optimal_one(m, data):
    """From a random start policy the iteration ends at a policy greedy for Storm's values."""
    model, engine = _engine(m)
    q = data.draw(points(model.parameters))
    s = int(engine.built.model.initial_states[0])
    A = _ahead.Ahead(engine.am, engine.ahead(s))
    qv = A.point(q)
    P, rewards = A.matrix(qv), (A.reward(qv, "cost"), A.reward(qv, "unsafe"))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    start = A.starts + (rng.random(A.n) * np.diff(A.groups)).astype(np.int64)
    opt = iterate(A, P, rewards, "cost", start)
    assert opt is not None
    _, _, values = _storm(engine, q, s)
    rows = engine.am.groups[:-1].copy()
    rows[A.states] = A.rows[opt.values.sel]
    for state in A.states:
        _optimal_choice(engine, q, rows, values, int(state))
    assert np.array_equal(local_rows(A, rows), opt.values.sel)


@pytest.mark.parametrize("n, k", [(1, 1), (50, 3), (2000, 2)])
def test_the_substitution_is_scipys_triangular_solve(n, k):
    """The direct call of SuperLU's triangular solve gives what spsolve_triangular gives."""
    rng = np.random.default_rng(n)
    L = sp.random(n, n, density=min(1.0, 5.0 / n), random_state=rng, format="csr")
    L = sp.tril(L, -1, format="csr") * -0.1 + sp.identity(n, format="csr")
    Lc = sp.csc_matrix(L)
    Lc.sort_indices()
    B = rng.random((k, n))
    got = _ahead._substitute(n, Lc.data, (Lc.indices.astype(np.intc), Lc.indptr.astype(np.intc)), B.copy())
    want = spla.spsolve_triangular(sp.csr_matrix(L), B.T, lower=True).T
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)


@settings(max_examples=10, **SETTINGS)
@given(m=parametric_mdps(max_states=5, max_actions=2, stopping=False), data=st.data())
def test_a_model_that_may_not_stop_is_left_to_storm(m, data):
    model, engine = _engine(m)
    if engine.stopping:  # drawn stopping after all: nothing to show here
        return
    q = data.draw(points(model.parameters))
    s = int(engine.built.model.initial_states[0])
    sol = engine.solve(q, s)
    assert not engine.certifying and not sol.certified and engine.stats["storm"] == 1
