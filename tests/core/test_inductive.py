"""The inductive certificate of a chain's expected reward (twinguard.verifier.core.inductive): its bounds hold
the exact value, computed here in rational arithmetic, and they are tight."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from twinguard.verifier.core.graph import almost_surely_reaching
from twinguard.verifier.core.inductive import expected_reward_bounds


@st.composite
def chains(draw):
    """A random chain of n states with integer weights; state n-1 is the target, some states may
    loop without cost, some may never reach the target (value infinity)."""
    n = draw(st.integers(2, 7))
    rows = []
    for s in range(n - 1):
        targets = draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=4, unique=True))
        rows.append({t: draw(st.integers(1, 9)) for t in targets})
    rows.append({n - 1: 1})
    reward = [draw(st.sampled_from([0, 0, 1, 3, 7])) for _ in range(n)]
    return n, rows, reward


def exact_values(n, rows, reward, sure):
    """The expected rewards of the almost-surely-reaching non-target states, in fractions
    (Gauss-Jordan on (I - A) x = b)."""
    idx = [s for s in range(n - 1) if sure[s]]
    pos = {s: i for i, s in enumerate(idx)}
    m = len(idx)
    M = [[Fraction(0)] * (m + 1) for _ in range(m)]
    for i, s in enumerate(idx):
        total = sum(rows[s].values())
        M[i][i] += 1
        for t, w in rows[s].items():
            if t in pos:
                M[i][pos[t]] -= Fraction(w, total)
        M[i][m] = Fraction(reward[s])
    for c in range(m):
        piv = next(r for r in range(c, m) if M[r][c] != 0)
        M[c], M[piv] = M[piv], M[c]
        M[c] = [v / M[c][c] for v in M[c]]
        for r in range(m):
            if r != c and M[r][c] != 0:
                M[r] = [a - M[r][c] * b for a, b in zip(M[r], M[c])]
    return {s: M[pos[s]][m] for s in idx}


def as_matrix(n, rows):
    P = np.zeros((n, n))
    for s, row in enumerate(rows):
        total = sum(row.values())
        for t, w in row.items():
            P[s, t] = w / total
    return sp.csr_matrix(P)


@settings(max_examples=150, deadline=None)
@given(chains())
def test_the_certified_bounds_hold_the_exact_value(chain):
    n, rows, reward = chain
    P = as_matrix(n, rows)
    target = np.zeros(n, dtype=bool)
    target[n - 1] = True
    sure = almost_surely_reaching(P, target)
    exact = exact_values(n, rows, reward, sure)
    for s in range(n):
        got = expected_reward_bounds(P, np.array(reward, dtype=float), target, s)
        assert got is not None, (s, rows, reward)
        v, lo, hi = got
        if s == n - 1:
            assert (v, lo, hi) == (0.0, 0.0, 0.0)
        elif not sure[s]:
            assert v == lo == hi == float("inf")
        else:
            assert Fraction(lo) <= exact[s] <= Fraction(hi), (s, lo, float(exact[s]), hi)
            assert hi - lo <= 1e-6 * max(1.0, float(exact[s]))  # tight, not just sound
            assert lo <= v <= hi


def test_almost_sure_reachability_is_a_graph_fact():
    # 0 -> 1 (a zero-cost loop 1 <-> 2 that leaks to the target 3), 4 never leaves itself
    rows = [{1: 1}, {2: 1, 3: 1}, {1: 1}, {3: 1}, {4: 1}]
    P = as_matrix(5, rows)
    target = np.array([False, False, False, True, False])
    np.testing.assert_array_equal(almost_surely_reaching(P, target), [True, True, True, True, False])


@settings(max_examples=60, deadline=None)
@given(chains())
def test_expected_visits_are_bounded_by_the_transposed_certificate(case):
    """fixed_point_bounds on the transpose of a chain's transient part bounds the expected number
    of visits of every state from state 0 (rational arithmetic: v = e_0 + A^T v)."""
    from twinguard.verifier.core.inductive import fixed_point_bounds

    n, rows, _ = case
    P = sp.csr_matrix(as_matrix(n, rows))
    target = np.zeros(n, dtype=bool)
    target[n - 1] = True
    sure = almost_surely_reaching(P, target)
    idx = [s for s in range(n - 1) if sure[s]]
    if 0 not in idx:
        return
    A = sp.csr_matrix(P[idx][:, idx])
    got = fixed_point_bounds(A.T.tocsr(), np.array([1.0 if s == 0 else 0.0 for s in idx]))
    assert got is not None
    x, lower, upper = got
    # the exact visits: the expected reward with the roles transposed, by Gauss-Jordan in fractions
    pos = {s: i for i, s in enumerate(idx)}
    m = len(idx)
    M = [[Fraction(int(i == j)) for j in range(m)] + [Fraction(int(idx[i] == 0))] for i in range(m)]
    for s in idx:
        total = sum(rows[s].values())
        for t, w in rows[s].items():
            if t in pos:
                M[pos[t]][pos[s]] -= Fraction(w, total)
    for c in range(m):
        piv = next(r for r in range(c, m) if M[r][c] != 0)
        M[c], M[piv] = M[piv], M[c]
        M[c] = [v / M[c][c] for v in M[c]]
        for r in range(m):
            if r != c and M[r][c] != 0:
                M[r] = [a - M[r][c] * b for a, b in zip(M[r], M[c])]
    for i in range(m):
        exact = M[i][m]
        # the matrix holds the weights' doubles: the bounds are of that chain, within its rounding
        assert Fraction(lower[i]) * (1 - Fraction(1, 10**12)) <= exact <= Fraction(upper[i]) * (1 + Fraction(1, 10**12))
        assert lower[i] <= x[i] <= upper[i]
