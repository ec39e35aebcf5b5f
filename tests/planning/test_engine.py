"""The engine's pieces on their own: the affine model equals Storm's instantiation, a policy's
evaluation holds the independent solver's values inside its bounds (acyclic and cyclic chains),
the greedy policy is greedy, and a solution's bounds and gap agree with the full checker."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.support import scenario_toml
from twinguard.generator import parse_scenario, write_model
from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.planning import Checker, solve
from twinguard.verifier.planning.affine import AffineModel, NotAffine
from twinguard.verifier.planning.engine import Engine, gap
from twinguard.verifier.planning.policy_values import Policy, _cyclic, _fixpoint, _system, evaluate, greedy

CYCLE = """mdp
const double p;
module m
  s : [0..3] init 0;
  [back] s=1 -> p:(s'=0) + (1-p):(s'=2);
  [go] s=0 -> p:(s'=1) + (1-p):(s'=3);
  [stay] s=0 -> 0.5:(s'=0) + 0.5:(s'=1);
  [stop] s>=2 -> true;
endmodule
rewards "cost"
  [go] true : 2;
  [stay] true : 1;
  [back] true : 3*p;
endrewards
label "goal" = s=2;
label "crash" = s=3;
label "done" = s>=2;
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("engine")
    s = parse_scenario(
        scenario_toml(width=4, height=3, targets=((3, 2),), no_fly=((1, 1),), failure_level=3, failure_cost=300),
        str(folder / "tiny.toml"),
    )
    prism, _ = write_model(s, folder)
    built = storm.build(prism, stochastic_by_construction=True)
    checker = Checker(built.program)
    mid = built.instantiate({"q_gen": 0.5, "q_agg": 0.5})
    return built, checker, Engine(built, checker, stopping=checker.stops(mid))


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(qg=st.floats(0.001, 0.999), qa=st.floats(0.001, 0.999))
def test_the_affine_model_is_storms_instantiation(tiny, qg, qa):
    built, _, eng = tiny
    q = {"q_gen": qg, "q_agg": qa}
    ref = storm.export_arrays(built.instantiate(q), rewards=("cost", "steps"))
    M = eng.am.matrix(q)
    assert np.array_equal(M.indptr, ref.matrix.indptr) and np.array_equal(M.indices, ref.matrix.indices)
    np.testing.assert_allclose(M.data, ref.matrix.data, rtol=0, atol=4e-16)
    np.testing.assert_allclose(eng.am.costs(q), ref.rewards["cost"], rtol=1e-14, atol=1e-12)
    np.testing.assert_array_equal(eng.am.step_counts(q), ref.rewards["steps"])


def _two_parameter_model(tmp_path, prob: str):
    path = tmp_path / "prod.prism"
    path.write_text(
        "mdp\nconst double p;\nconst double r;\nmodule m\n  s : [0..1] init 0;\n"
        f"  [a] s=0 -> {prob}:(s'=1) + (1-{prob}):(s'=0);\n  [b] s=1 -> true;\nendmodule\n"
        "rewards \"cost\"\n  [a] true : 1;\nendrewards\nlabel \"goal\" = s=1;\nlabel \"crash\" = false;\n"
        "label \"done\" = s=1;\n"
    )
    return path


def test_a_product_of_parameters_is_a_multilinear_entry(tmp_path):
    # issue 25: the engine takes products of parameters (polynomial entries), evaluated exactly
    am = AffineModel.of(storm.build(_two_parameter_model(tmp_path, "p*r")))
    assert am.has_polynomials and am.multilinear
    q = {"p": 0.3, "r": 0.7}
    M = am.matrix(q).toarray()
    assert M[0, 1] == pytest.approx(0.3 * 0.7, abs=1e-15) and M[0, 0] == pytest.approx(1 - 0.3 * 0.7, abs=1e-15)


def test_a_parameter_in_a_denominator_is_not_affine(tmp_path):
    with pytest.raises(NotAffine):
        AffineModel.of(storm.build(_two_parameter_model(tmp_path, "p/(p+r)")))


def _independent(am, M, costs, rows, state):
    P = M[rows].tocsr()
    safety = solve.reach_probability(P, am.goal, am.crash)[state]
    cost = solve.expected_reward(P, np.where(am.done, 0.0, costs[rows]), am.done)[state]
    return safety, cost


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(qg=st.floats(0.01, 0.9), qa=st.floats(0.01, 0.9), seed=st.integers(0, 10_000), start=st.integers(0, 10_000))
def test_a_random_policy_is_evaluated_inside_its_bounds(tiny, qg, qa, seed, start):
    _, _, eng = tiny
    am, q = eng.am, {"q_gen": qg, "q_agg": qa}
    rng = np.random.default_rng(seed)
    counts = np.diff(am.groups)
    rows = am.groups[:-1] + (rng.random(am.n_states) * counts).astype(np.int64)
    state = start % am.n_states
    ev = evaluate(am, Policy(am, rows).chain(state), q)
    safety, cost = _independent(am, am.matrix(q), am.costs(q), rows, state)
    assert ev.safety.lower <= safety + 1e-13 and safety - 1e-13 <= ev.safety.upper
    if np.isfinite(cost):
        assert ev.cost.lower <= cost * (1 + 1e-12) + 1e-12 and cost * (1 - 1e-12) - 1e-12 <= ev.cost.upper
    assert ev.safety.width < 1e-9 and ev.cost.width <= 1e-7 * max(1.0, ev.cost.value)


@pytest.mark.parametrize("p", [0.1, 0.5, 0.9])
def test_a_cyclic_chain_is_solved_and_bounded(tmp_path, p):
    """A cyclic chain is solved by sparse LU; its bounds hold the independent value, as the Jacobi
    sweeps' (the fallback) do."""
    path = tmp_path / "cycle.prism"
    path.write_text(CYCLE)
    built = storm.build(path)
    am = AffineModel.of(built)
    q = {"p": p}
    for choice in (0, 1):  # state 0: go (acyclic: 0 -> 1 -> 0?) or stay
        rows = am.groups[:-1].copy()
        rows[0] += choice
        chain = Policy(am, rows).chain(0)
        ev = evaluate(am, chain, q)
        safety, cost = _independent(am, am.matrix(q), am.costs(q), rows, 0)
        assert not chain.acyclic
        assert ev.safety.lower <= safety <= ev.safety.upper and ev.cost.lower <= cost <= ev.cost.upper
        assert ev.safety.width < 1e-9
        P, B = _system(am, chain, q)
        X, _, _ = _cyclic(P, B)
        Y, sweeps, _ = _fixpoint(P, B)
        assert sweeps > 0 and np.allclose(X, Y, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("label, expected", [("goal", 1.0), ("crash", 0.0)])
def test_a_chain_from_a_goal_or_crash_state_is_decided_there(tmp_path, label, expected):
    """From a goal state !crash U goal holds at once, on a cyclic policy too (it was 0: a done state
    carries no value in the sweep)."""
    path = tmp_path / "cycle.prism"
    path.write_text(CYCLE)
    am = AffineModel.of(storm.build(path))
    rows = am.groups[:-1].copy()
    rows[0] += 1  # stay: a cycle at state 0
    policy = Policy(am, rows)
    assert not policy.chain(0).acyclic
    start = int(np.flatnonzero(am.goal if label == "goal" else am.crash)[0])
    ev = evaluate(am, policy.chain(start), {"p": 0.5})
    assert ev.safety == Bounds.exact(expected) and ev.cost.value == 0.0


def test_the_greedy_policy_takes_a_minimal_choice(tiny):
    _, _, eng = tiny
    am, q = eng.am, {"q_gen": 0.2, "q_agg": 0.4}
    M, c = am.matrix(q), am.costs(q)
    V = np.random.default_rng(1).random(am.n_states) * 100
    rows = greedy(am, M, c, V)
    Q = c + M @ V
    assert np.all(am.state_of[rows] == np.arange(am.n_states))
    assert np.allclose(Q[rows], np.minimum.reduceat(Q, am.groups[:-1]))


@pytest.mark.parametrize("q", [{"q_gen": 0.05, "q_agg": 0.2}, {"q_gen": 0.3, "q_agg": 0.6}])
def test_a_solution_agrees_with_the_full_checker(tiny, q):
    built, checker, eng = tiny
    state = int(built.model.initial_states[0])
    sol = eng.solve(q, state)
    a = checker.analyse(built.instantiate(q), 0.5)
    ev = eng.assess(sol.policy, state, q)
    assert sol.optimum.lower <= a.min_cost.upper and a.min_cost.lower <= sol.optimum.upper
    assert ev.cost.upper >= sol.optimum.lower and 0.0 <= gap(ev.cost, sol.optimum) < 1e-5
    safest, best = eng.safest(q, state)
    assert best.lower <= a.max_safety.upper and a.max_safety.lower <= best.upper
    assert eng.assess(safest, state, q).safety.upper >= best.lower - 1e-9


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(qg=st.floats(0.01, 0.9), qa=st.floats(0.01, 0.9), seed=st.integers(0, 10**6))
def test_solving_only_the_states_ahead_gives_the_whole_solve_there(tiny, qg, qa, seed):
    """The engine solves only the states some scheduler can still reach (Storm's maybe-state
    hint): there the values are the whole solve's, within both solves' precision, and its sound
    bounds at the current state hold the whole solve's value, for the cost and for the safety."""
    built, checker, eng = tiny
    q = {"q_gen": qg, "q_agg": qa}
    rng = np.random.default_rng(seed)
    state = int(rng.choice(np.flatnonzero(~eng.am.done)))
    ahead = eng.ahead(state)
    assert ahead[state] and not ahead[eng.am.done].any()
    # closed: every successor of a state ahead is ahead or done
    succ = eng.am.indices[
        np.concatenate(
            [np.arange(eng.am.indptr[r], eng.am.indptr[r + 1]) for r in np.flatnonzero(ahead[eng.am.state_of])]
        )
    ]
    assert (ahead | eng.am.done)[succ].all()
    mdp = built.instantiate(q, valuations=False)
    for name, fixed in (("min_cost", None), ("min_unsafe", eng.am.crash & ~eng.am.goal)):
        prop = checker.properties[name]
        whole, wb = storm.value_vectors(mdp, prop, checker.env, at=state, what=name)
        part, pb = storm.value_vectors(
            mdp, prop, checker.env, at=state, what=name, hint=storm.only_these_states(ahead, fixed)
        )
        assert pb.lower <= wb.value <= pb.upper and wb.lower <= part[state] <= wb.upper, (name, wb, pb)
        np.testing.assert_allclose(part[ahead], whole[ahead], rtol=1e-5, atol=1e-9, err_msg=name)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 40),
    edges=st.lists(st.tuples(st.integers(0, 39), st.integers(0, 39)), max_size=120),
    seed=st.integers(0, 10**6),
)
def test_the_topological_key_orders_every_edge_or_finds_the_cycle(n, edges, seed):
    """A policy's chain is solved by substitution in the order of its key: every edge must go to a
    smaller key, and a graph with a cycle (a self-loop included) must be told apart, as the
    level-by-level peeling (_graphs.heights) tells it."""
    import scipy.sparse as sp

    from twinguard.verifier.planning._graphs import heights
    from twinguard.verifier.planning.policy_values import _topological_key

    edges = [(u % n, v % n) for u, v in edges]
    rng = np.random.default_rng(seed)
    if edges and rng.random() < 0.5:  # half of the cases: make it acyclic along a random order
        rank = rng.permutation(n)
        edges = [(u, v) if rank[u] > rank[v] else (v, u) for u, v in edges if u != v]
    rows, cols = zip(*edges) if edges else ((), ())
    graph = sp.csr_matrix((np.ones(len(edges)), (list(rows), list(cols))), shape=(n, n))
    graph.sum_duplicates()
    key, levels = _topological_key(graph), heights(graph)
    assert (key is None) == (levels is None)
    if key is not None:
        coo = graph.tocoo()
        assert np.all(key[coo.row] > key[coo.col])
