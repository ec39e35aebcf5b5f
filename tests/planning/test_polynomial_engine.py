"""The engine's certified solves on models whose transition probabilities are products of
parameters (issue 25's polynomial entries), re-checked independently. On random small parametric
MDPs of product transitions (``twinguard.testing.product_mdps``) and random sequences of estimates
solved as a mission solves them (each warm-started from the one before): the optimum's bounds hold
Storm's sound values and the exact optimum (every deterministic policy evaluated in rational
arithmetic from the model's own description, not from Storm), the policy found is optimal by
Storm's values, its own bounds hold its exact value, and so does the best safety. A model whose
product entry rounds visibly in floating point still certifies, its bounds holding the exact value
computed with ``fractions.Fraction``."""

from __future__ import annotations

import itertools
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from twinguard.testing import ProductMDP, product_mdps
from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.planning import Checker, _ahead
from twinguard.verifier.planning.engine import Engine
from twinguard.verifier.planning.policy_iteration import evaluate

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
REL = 1e-6  # Storm's precision (the checker's default)


def _engine(path: Path) -> Engine:
    built = storm.build(path)
    checker = Checker(built.program)
    mid = built.instantiate({p: 0.5 for p in built.parameters})
    return Engine(built, checker, stopping=checker.stops(mid))


def _solve_exact(n: int, rows: list[tuple[Fraction, dict[int, Fraction]]]) -> list[Fraction]:
    """x = r + P x over states 0..n-1 (row i: (r_i, {j: P_ij}) with j < n), by Gauss-Jordan in
    rational arithmetic."""
    A = [[Fraction(int(i == j)) - rows[i][1].get(j, Fraction(0)) for j in range(n)] + [rows[i][0]] for i in range(n)]
    for c in range(n):
        pivot = next(r for r in range(c, n) if A[r][c] != 0)
        A[c], A[pivot] = A[pivot], A[c]
        A[c] = [v / A[c][c] for v in A[c]]
        for r in range(n):
            if r != c and A[r][c] != 0:
                f = A[r][c]
                A[r] = [a - f * b for a, b in zip(A[r], A[c])]
    return [A[i][n] for i in range(n)]


def _exact_values(mdp: ProductMDP, q: dict[str, float], choice: list[int]) -> tuple[list[Fraction], list[Fraction]]:
    """The expected cost and the probability of crashing of the policy taking action ``choice[s]``
    at state s, exactly at the doubles q, from the model's description alone (its cost reward is
    by action name: the last state's action of a name gives that name's cost, as in its PRISM text)."""
    n = mdp.n
    exact = {p: Fraction(v) for p, v in q.items()}
    costs = {a.name: a.cost for acts in mdp.actions for a in acts}
    cost_rows, unsafe_rows = [], []
    for s in range(n):
        a = mdp.actions[s][choice[s]]
        P: dict[int, Fraction] = {}
        crash = Fraction(0)
        for b in a.branches:
            p = Fraction(1)
            for name, y in zip(a.parameters, b.outcome):
                p *= exact[name] if y else 1 - exact[name]
            if b.successor < n:
                P[b.successor] = P.get(b.successor, Fraction(0)) + p
            elif b.successor == n + 1:
                crash += p
        cost_rows.append((Fraction(costs[a.name]), P))
        unsafe_rows.append((crash, P))
    return _solve_exact(n, cost_rows), _solve_exact(n, unsafe_rows)


def _contains(b: Bounds, x: Fraction, what: str) -> None:
    assert Fraction(b.lower) <= x <= Fraction(b.upper), (what, b, float(x))


def _overlap(a: Bounds, b: Bounds, what: str) -> None:
    assert a.lower <= b.upper * (1 + 1e-12) + 1e-12 and b.lower <= a.upper * (1 + 1e-12) + 1e-12, (what, a, b)


def _action_index(mdp: ProductMDP, engine: Engine, arrays: storm.ModelArrays, rows: np.ndarray) -> list[int]:
    """Each deciding state's action (an index into mdp.actions[s]) under the policy's global rows."""
    out = []
    for s in range(mdp.n):
        name = arrays.action_of(int(rows[engine.built.state_index({"s": s})]))
        out.append(next(i for i, a in enumerate(mdp.actions[s]) if a.name == name))
    return out


def _estimates(names: tuple[str, ...]) -> st.SearchStrategy[dict[str, float]]:
    return st.fixed_dictionaries({p: st.floats(0.02, 0.98) for p in names})


@settings(max_examples=20, **SETTINGS)
@given(mdp=product_mdps(max_states=4, max_actions=2, max_factors=2), data=st.data())
def test_warm_started_solves_of_product_entries_hold_storms_values_and_the_exact_optimum(tmp_path, mdp, data):
    path = tmp_path / "product.prism"
    path.write_text(mdp.prism())
    engine = _engine(path)
    assume(engine.stopping)
    assert engine.certifying and engine.am.has_polynomials == any(len(a.parameters) > 1 for s in mdp.actions for a in s)
    arrays = storm.export_arrays(engine.built.instantiate({p: 0.5 for p in engine.built.parameters}))
    s0 = engine.built.state_index({"s": 0})
    policies = [list(c) for c in itertools.product(*[range(len(acts)) for acts in mdp.actions])]
    previous = None
    for _ in range(data.draw(st.integers(2, 5), label="estimates")):
        q = data.draw(_estimates(mdp.parameters), label="q")
        sol = engine.solve(q, s0, start=previous)
        exact = [_exact_values(mdp, q, c) for c in policies]
        # the exact optimum and the best safety, over every deterministic policy
        best_cost = min(cost[0] for cost, _ in exact)
        best_safety = 1 - min(unsafe[0] for _, unsafe in exact)
        _contains(sol.optimum, best_cost, "the optimum")
        mdp_q = engine.built.instantiate(q, valuations=False)
        storm_cost, storm_bounds = storm.value_vectors(
            mdp_q, engine.checker.properties["min_cost"], engine.checker.env, at=s0, what="min cost"
        )
        _overlap(sol.optimum, storm_bounds, "the optimum against Storm's")
        # the decision: a minimal row by Storm's values at every state, within Storm's precision
        am = engine.am
        Q = am.costs(q) + am.matrix(q) @ np.where(am.done, 0.0, storm_cost)
        for s in range(mdp.n):
            i = engine.built.state_index({"s": s})
            lo, hi = am.groups[i], am.groups[i + 1]
            assert Q[sol.policy.rows[i]] <= Q[lo:hi].min() * (1 + REL) + 1e-9, (s, Q[lo:hi])
        # the policy's own bounds hold its exact cost and safety
        mine = exact[policies.index(_action_index(mdp, engine, arrays, sol.policy.rows))]
        ev = engine.assess(sol.policy, s0, q)
        _contains(ev.cost, mine[0][0], "the min-cost policy's cost")
        _contains(ev.safety, 1 - mine[1][0], "the min-cost policy's safety")
        safest, best = engine.safest(q, s0, start=sol)
        _contains(best, best_safety, "the best safety")
        sev = engine.assess(safest, s0, q)
        theirs = exact[policies.index(_action_index(mdp, engine, arrays, safest.rows))]
        _contains(sev.safety, 1 - theirs[1][0], "the safest policy's safety")
        previous = sol
    assert engine.stats["certified"] + engine.stats["storm"] >= 2


def _rounding_model(tmp_path: Path, k: int, m: int) -> Path:
    """Two ways from s = 0 to the goal: ``try`` succeeds with q^k (1-q)^m (a product whose
    floating-point value is off the exact one by several roundings) and retries otherwise; ``walk``
    takes the goal at a fixed cost; ``risk`` crashes with r (1-q)."""
    p = f"q^{k}*(1-q)^{m}" if m else f"q^{k}"
    path = tmp_path / "rounding.prism"
    path.write_text(
        "mdp\nconst double q;\nconst double r;\nmodule m\n  s : [0..2] init 0;\n"
        f"  [try] s=0 -> {p} : (s'=1) + 1-({p}) : (s'=0);\n"
        "  [walk] s=0 -> 1 : (s'=1);\n"
        "  [risk] s=0 -> r*(1-q) : (s'=2) + 1-r*(1-q) : (s'=1);\n"
        "  [stop] s>=1 -> true;\nendmodule\n"
        'rewards "cost"\n  [try] true : 1;\n  [walk] true : 1000000;\n  [risk] true : 500000;\nendrewards\n'
        'label "goal" = s=1;\nlabel "crash" = s=2;\nlabel "done" = s>=1;\n'
    )
    return path


@pytest.mark.parametrize("k,m,q,r", [(7, 5, 0.3, 0.1), (3, 9, 0.1, 0.3), (11, 0, 0.4, 0.7), (5, 5, 0.7, 0.9)])
def test_a_product_entry_that_rounds_still_certifies_soundly(tmp_path, k, m, q, r):
    engine = _engine(_rounding_model(tmp_path, k, m))
    assert engine.certifying and engine.am.has_polynomials
    point = {"q": q, "r": r}
    s0 = engine.built.state_index({"s": 0})
    qe, re_ = Fraction(q), Fraction(r)
    success = qe**k * (1 - qe) ** m
    exact = {"try": 1 / success, "walk": Fraction(1_000_000), "risk": Fraction(500_000)}
    # the rounding matters: the entry in floating point is not the exact product
    A = _ahead.Ahead(engine.am, engine.ahead(s0))
    P, rewards, deviation = A.instantiate(point)
    values, errors = engine.am.function_values(np.array([q, r]))
    assert deviation > 0.0 and np.all(errors > 0.0)
    assert any(Fraction(float(v)) != success for v in values)
    # a cold solve (Storm's start) and a warm one: certified, the exact optimum inside
    cold = engine.solve(point, s0)
    warm = engine.solve(point, s0, start=cold)
    assert cold.certified and warm.certified
    best = min(exact.values())
    for sol in (cold, warm):
        _contains(sol.optimum, best, "the optimum")
        assert sol.optimum.width < 1e-9 * float(best)  # tight: a few roundings, not Storm's precision
    # every policy's certified values hold its exact cost (the one choice at s = 0 decides)
    lo = int(engine.am.groups[s0])
    arrays = storm.export_arrays(engine.built.instantiate(point))
    for row in range(lo, int(engine.am.groups[s0 + 1])):
        rows = engine.am.groups[:-1].copy()
        rows[s0] = row
        pv = engine.warm.values_of_rows(A, point, rows)
        assert pv is not None
        _contains(pv.cost_at(s0), exact[arrays.action_of(row)], f"the cost of {arrays.action_of(row)}")
        if arrays.action_of(row) == "risk":
            _contains(pv.safety_at(s0), 1 - re_ * (1 - qe), "the safety of risk")
    # the instantiation's deviation is required where the rows ahead have polynomial entries
    with pytest.raises(ValueError, match="deviation"):
        evaluate(A, P, rewards, A.starts.copy())


@settings(max_examples=200, deadline=None)
@given(
    k=st.integers(0, 6),
    m=st.integers(0, 6),
    g=st.sampled_from([Fraction(1), Fraction(3), Fraction(1, 3), Fraction(7, 10)]),
    c=st.sampled_from([Fraction(1), Fraction(1, 3), Fraction(2, 7)]),
    q=st.floats(1e-6, 0.3),
    r=st.floats(0.0, 1.0),
)
def test_each_functions_error_bound_holds_its_exact_value(k, m, g, c, q, r):
    """The vectorised evaluation of factored functions c q^k (1 - g q)^m r and of functions that do
    not factor: the bound of each covers its distance to the exact rational value."""
    from twinguard.verifier.core.polynomials import Polynomial, factor
    from twinguard.verifier.planning.affine import AffineModel

    Q, R = Polynomial.variable(2, 0), Polynomial.variable(2, 1)
    one = Polynomial.constant(2, 1)
    prod = (Q**k * (one - Q.scaled(g)) ** m * R).scaled(c)
    other = one - prod  # does not factor (a sum)
    functions = (prod, other)
    am = AffineModel.__new__(AffineModel)
    am.parameters, am.functions, am.factored = ["q", "r"], functions, tuple(factor(f) for f in functions)
    values, errors = am.function_values(np.array([q, r]))
    exact_point = [Fraction(q), Fraction(r)]
    for f, v, e in zip(functions, values, errors):
        exact = sum(
            (coef * exact_point[0] ** mono[0] * exact_point[1] ** mono[1] for mono, coef in f.terms.items()),
            Fraction(0),
        )
        assert abs(Fraction(float(v)) - exact) <= Fraction(float(e)), (f.text(["q", "r"]), v, float(exact), e)
