"""The independent solver behind the certificates (twinguard.verifier.planning.solve), on hand-built chains
with closed-form values."""

import numpy as np
import pytest
import scipy.sparse as sp

from twinguard.verifier.planning import solve


def _mask(n, idx):
    m = np.zeros(n, dtype=bool)
    m[list(idx)] = True
    return m


def gamblers_ruin(N, p):
    """States 0..N; from 0 < i < N up with probability p, down with 1 - p; 0 and N absorbing."""
    rows, cols, vals = [0, N], [0, N], [1.0, 1.0]
    for i in range(1, N):
        rows += [i, i]
        cols += [i + 1, i - 1]
        vals += [p, 1 - p]
    return sp.csr_matrix((vals, (rows, cols)), shape=(N + 1, N + 1))


def ruin_win(N, p, i):
    if p == 0.5:
        return i / N
    r = (1 - p) / p
    return (1 - r**i) / (1 - r**N)


def ruin_duration(N, p, i):
    if p == 0.5:
        return i * (N - i)
    q = 1 - p
    return i / (q - p) - N / (q - p) * (1 - (q / p) ** i) / (1 - (q / p) ** N)


@pytest.mark.parametrize("N, p", [(10, 0.5), (10, 0.45), (7, 0.7), (25, 0.51)])
def test_gamblers_ruin_win_probability(N, p):
    P = gamblers_ruin(N, p)
    x = solve.reach_probability(P, target=_mask(N + 1, [N]), avoid=_mask(N + 1, [0]))
    np.testing.assert_allclose(x, [ruin_win(N, p, i) for i in range(N + 1)], rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("N, p", [(10, 0.5), (10, 0.45), (7, 0.7)])
def test_gamblers_ruin_expected_duration(N, p):
    P = gamblers_ruin(N, p)
    done = _mask(N + 1, [0, N])
    reward = np.where(done, 0.0, 1.0)
    e = solve.expected_reward(P, reward, done)
    np.testing.assert_allclose(e, [ruin_duration(N, p, i) for i in range(N + 1)], rtol=1e-10, atol=1e-12)
    assert e[0] == e[N] == 0.0


# a 3-state chain plus goal (3) and crash (4):
#   0 -> 1 (0.5), 0 -> 0 (0.3), 0 -> crash (0.2);  1 -> goal (0.6), 1 -> 0 (0.4);  2 -> 2 (1), a trap
THREE = sp.csr_matrix(
    np.array(
        [
            [0.3, 0.5, 0.0, 0.0, 0.2],
            [0.4, 0.0, 0.0, 0.6, 0.0],
            [0.0, 0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 1.0],
        ]
    )
)
GOAL, CRASH = _mask(5, [3]), _mask(5, [4])


def test_reach_probability_of_the_three_state_chain():
    # x0 = 0.3 x0 + 0.5 x1, x1 = 0.6 + 0.4 x0  =>  0.7 x0 = 0.3 + 0.2 x0  =>  x0 = 0.6, x1 = 0.84
    x = solve.reach_probability(THREE, GOAL, CRASH)
    np.testing.assert_allclose(x, [0.6, 0.84, 0.0, 1.0, 0.0], rtol=1e-12)


def test_avoided_states_block_the_paths_through_them():
    # avoiding state 1 as well: nothing reaches the goal except the goal itself
    x = solve.reach_probability(THREE, GOAL, CRASH | _mask(5, [1]))
    np.testing.assert_array_equal(x, [0.0, 0.0, 0.0, 1.0, 0.0])


def test_one_state_to_solve():
    # 0 -> 0 (a), 0 -> goal (b), 0 -> crash (c): P = b / (1 - a)
    a, b, c = 0.5, 0.3, 0.2
    P = sp.csr_matrix(np.array([[a, b, c], [0, 1, 0], [0, 0, 1]]))
    x = solve.reach_probability(P, _mask(3, [1]), _mask(3, [2]))
    assert x[0] == pytest.approx(b / (1 - a), rel=1e-14)
    e = solve.expected_reward(P, np.array([2.0, 0, 0]), _mask(3, [1, 2]))
    assert e[0] == pytest.approx(2.0 / (1 - a), rel=1e-14)


def test_expected_reward_of_the_three_state_chain():
    # until goal or crash: e0 = 1 + 0.3 e0 + 0.5 e1, e1 = 2 + 0.4 e0  =>  0.5 e0 = 2  =>  e0 = 4, e1 = 3.6
    e = solve.expected_reward(THREE, np.array([1.0, 2.0, 5.0, 0.0, 0.0]), GOAL | CRASH)
    np.testing.assert_allclose(e[[0, 1, 3, 4]], [4.0, 3.6, 0.0, 0.0], rtol=1e-12)
    assert np.isinf(e[2])  # the trap never gets there


def test_expected_reward_is_infinite_where_the_target_is_not_reached_almost_surely():
    # until the goal only: 0 and 1 can crash (never the goal afterwards), so both are infinite,
    # even a state of zero reward; the goal itself costs nothing
    e = solve.expected_reward(THREE, np.zeros(5), GOAL)
    assert np.isinf(e[[0, 1, 2, 4]]).all() and e[3] == 0.0


def test_expected_reward_is_finite_where_the_target_is_reached_almost_surely_despite_a_trap_elsewhere():
    # 0 -> 1 (1); 1 -> done (1); 2 -> trap (0.5), 2 -> 0 (0.5); 3 done; 4 trap
    P = sp.csr_matrix(
        np.array([[0, 1, 0, 0, 0], [0, 0, 0, 1, 0], [0.5, 0, 0, 0, 0.5], [0, 0, 0, 1, 0], [0, 0, 0, 0, 1.0]])
    )
    e = solve.expected_reward(P, np.array([1.0, 2.0, 3.0, 0, 0]), _mask(5, [3]))
    assert e[0] == 3.0 and e[1] == 2.0 and e[3] == 0.0
    assert np.isinf(e[2]) and np.isinf(e[4])


def test_explicit_zero_entries_are_not_edges():
    # an explicit 0.0 from state 0 to the trap (4) must not make state 0 "unsure"
    data = np.array([0.5, 0.5, 0.0, 1.0, 1.0, 1.0, 1.0])
    indices = np.array([1, 2, 4, 1, 2, 3, 4])
    indptr = np.array([0, 3, 4, 5, 6, 7])
    P = sp.csr_matrix((data, indices, indptr), shape=(5, 5))
    target = _mask(5, [1, 2])
    assert P.nnz == 7 and (P.data == 0).sum() == 1
    e = solve.expected_reward(P, np.array([1.0, 0, 0, 0, 0]), target)
    assert e[0] == 1.0 and np.isinf(e[3]) and np.isinf(e[4])
    x = solve.reach_probability(P, _mask(5, [1]), _mask(5, [4]))
    assert x[0] == 0.5 and x[2] == 0.0
    assert not solve.can_reach(P, _mask(5, [4]), ~_mask(5, [4]))[0]


def test_can_reach_stays_inside_allowed():
    # a line 0 -> 1 -> 2 -> 3: 0 reaches 3 only through 1 and 2
    P = sp.csr_matrix(np.eye(4, k=1) + np.diag([0, 0, 0, 1.0]))
    target = _mask(4, [3])
    np.testing.assert_array_equal(solve.can_reach(P, target, np.ones(4, bool)), [True] * 4)
    np.testing.assert_array_equal(solve.can_reach(P, target, _mask(4, [0, 2])), [False, False, True, True])
    np.testing.assert_array_equal(solve.can_reach(P, np.zeros(4, bool), np.ones(4, bool)), [False] * 4)


def test_a_randomly_weighted_chain_matches_a_dense_solve():
    rng = np.random.default_rng(11)
    n = 12
    W = rng.uniform(0, 1, (n, n)) * (rng.uniform(0, 1, (n, n)) < 0.4)
    W[:, -2] += 0.05  # every transient state leaks to goal (n-2) ...
    W[:, -1] += 0.05  # ... and crash (n-1)
    W[-2:] = 0
    W[-2, -2] = W[-1, -1] = 1
    P = W / W.sum(axis=1, keepdims=True)
    T = np.arange(n) < n - 2
    r = rng.uniform(0, 3, n) * T
    A = np.eye(T.sum()) - P[np.ix_(T, T)]
    x = solve.reach_probability(sp.csr_matrix(P), _mask(n, [n - 2]), _mask(n, [n - 1]))
    e = solve.expected_reward(sp.csr_matrix(P), r, ~T)
    np.testing.assert_allclose(x[T], np.linalg.solve(A, P[T, n - 2]), rtol=1e-10)
    np.testing.assert_allclose(e[T], np.linalg.solve(A, r[T]), rtol=1e-10)


@pytest.mark.parametrize("exit_probability", [1e-300, 2.2250738585072014e-308, 1e-20])
def test_a_cycle_left_below_the_doubles_resolution_reaches_its_target_surely(exit_probability):
    # 0 <-> 1 with probability 1 - e (stored as 1.0 below 1e-16), each leaving with e to 2 -> goal (3)
    e = exit_probability
    P = sp.csr_matrix(
        np.array(
            [
                [0.0, 1.0 - e, e, 0.0, 0.0],
                [1.0 - e, 0.0, e, 0.0, 0.0],
                [0.0, 0.0, 0.5, 0.5, 0.0],
                [0.0, 0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 0.0, 1.0],
            ]
        )
    )
    # every path leaves the cycle almost surely and then reaches the goal: 1 exactly, by the graph
    x = solve.reach_probability(P, _mask(5, [3]), _mask(5, [4]))
    np.testing.assert_array_equal(x, [1.0, 1.0, 1.0, 1.0, 0.0])


def test_a_state_that_leads_to_probability_one_states_takes_their_value():
    # 0 -> 1 (0.5), 0 -> crash (0.5); 1 -> 2 (1); 2 -> goal (1): 1 and 2 reach the goal surely (by
    # the graph), 0 is solved with them on the right-hand side
    P = sp.csr_matrix(
        np.array(
            [
                [0.0, 0.5, 0.0, 0.0, 0.5],
                [0.0, 0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 0.0, 1.0],
            ]
        )
    )
    x = solve.reach_probability(P, _mask(5, [3]), _mask(5, [4]))
    np.testing.assert_array_equal(x, [0.5, 1.0, 1.0, 1.0, 0.0])
