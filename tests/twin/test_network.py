"""The twin's dynamic network: damage dynamics, numpy filter vs exact pgmpy elimination, expected
Bernoulli counts, prediction."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.twin import network, pgmpy_network
from twinguard.verifier.twin.confusion import Confusion

N = 81
QS_PAPER = {"gentle": 0.02, "aggressive": 0.10}
FAST = settings(max_examples=8, deadline=None)


def random_likelihood(rng, smoothing=None):
    """A confusion-like smoothed likelihood C[o, d]: mostly right, z2 errors to neighbours."""
    counts = np.zeros((N, N), dtype=int)
    for d in range(N):
        i1, i2 = divmod(d, 9)
        p = np.zeros(9)
        p[i2] = rng.uniform(0.3, 1.0)
        for j in (i2 - 1, i2 + 1, i2 + 2):
            if 0 <= j < 9:
                p[j] = rng.uniform(0.0, 0.4)
        counts[d, 9 * i1 : 9 * i1 + 9] = rng.multinomial(100, p / p.sum())
    return Confusion(counts, 9).likelihood(smoothing if smoothing else rng.uniform(1e-4, 0.05))


def random_policy(rng, k):
    return rng.dirichlet(np.ones(k) * 0.7, size=N).T  # (k, N), columns sum to 1


def random_qs(rng, k):
    return {f"class{i}": float(rng.uniform(0.0, 0.6)) for i in range(k)}


# ---- damage dynamics -------------------------------------------------------------------------------
def test_panel_and_transition_structure():
    p = network.panel_matrix(0.1)
    assert p.shape == (9, 9) and p[8, 8] == 1.0 and p[0, 0] == pytest.approx(0.9) and p[0, 1] == 0.1
    assert np.all(np.triu(p, 2) == 0) and np.all(np.tril(p, -1) == 0)
    T = network.transition(0.1)
    np.testing.assert_allclose(T.sum(axis=1), 1.0)
    offsets = {j - i for i, j in zip(*np.nonzero(T))}
    assert offsets == {0, 1, 9, 10}  # the paper's 2^d diagonals
    assert T[network.state_index(2, 3), network.state_index(3, 4)] == pytest.approx(0.01)
    assert network.state_levels(network.state_index(4, 7)) == (4, 7)
    with pytest.raises(UsageError, match="probability"):
        network.panel_matrix(1.5)
    with pytest.raises(UsageError, match="levels"):
        network.transition(0.1, levels=1)


# ---- filtering ---------------------------------------------------------------------------------------
@FAST
@given(seed=st.integers(0, 2**32 - 1), steps=st.integers(1, 8), k=st.integers(1, 3))
def test_numpy_filter_equals_pgmpy_elimination(seed, steps, k):
    rng = np.random.default_rng(seed)
    qs = random_qs(rng, k)
    C = random_likelihood(rng)
    b0 = rng.dirichlet(np.ones(N) * 0.3)
    actions = [str(a) for a in rng.choice(list(qs), steps)]
    _, obs = network.simulate_trajectory(int(rng.choice(N, p=b0)), qs, actions, rng, C)
    ours = network.filter_sequence(b0, C, qs, actions, obs)
    ref = pgmpy_network.pgmpy_filter(b0, C, qs, actions, obs)
    assert ours.shape == ref.shape == (steps + 1, N)
    np.testing.assert_allclose(ours.sum(axis=1), 1.0, atol=1e-12)
    assert np.max(np.abs(ours - ref)) < 1e-12


def test_filter_object_history_and_errors():
    rng = np.random.default_rng(2)
    C = random_likelihood(rng)
    b0 = np.zeros(N)
    b0[0] = 1.0
    f = network.Filter(b0, C, QS_PAPER)
    f.step("aggressive", (0, 1))
    f.step(0, 1)  # class by position, observation by index
    assert f.t == 2 and f.actions == ["aggressive", "gentle"] and f.observations == [1, 1]
    assert f.history.shape == (3, N) and f.log_evidence < 0
    with pytest.raises(UsageError, match="unknown manoeuvre class"):
        f.step("reckless", 0)
    with pytest.raises(UsageError, match="outside"):
        f.step("gentle", 81)
    # impossible evidence: a noiseless sensor cannot see the wing heal
    eye = network.Filter(b0, np.eye(N), QS_PAPER)
    eye.step("gentle", 0)
    with pytest.raises(UsageError, match="impossible"):
        eye.step("gentle", network.state_index(5, 5))
    assert eye.t == 1 and np.all(np.isfinite(eye.belief))  # state unchanged after the error
    with pytest.raises(UsageError, match="sum to 1 over observations"):
        network.Filter(b0, np.ones((N, N)), QS_PAPER)
    with pytest.raises(UsageError, match="sum to 1"):
        network.Filter(np.ones(N), C, QS_PAPER)
    with pytest.raises(UsageError, match="non-empty mapping"):
        network.Filter(b0, C, {})
    with pytest.raises(UsageError, match="2 actions but 1 observations"):
        network.filter_sequence(b0, C, QS_PAPER, ["gentle", "gentle"], [0])


def test_filter_rates_can_change():
    b0 = np.full(N, 1.0 / N)
    C = random_likelihood(np.random.default_rng(3))
    f = network.Filter(b0, C, QS_PAPER)
    f.set_rates({"gentle": 0.3, "aggressive": 0.5})
    np.testing.assert_allclose(f.predicted("gentle"), b0 @ network.transition(0.3))


# ---- expected Bernoulli counts ---------------------------------------------------------------------
def test_expected_trials_identity_likelihood_gives_indicators():
    rng = np.random.default_rng(4)
    qs = {"gentle": 0.3, "aggressive": 0.6}
    eye = np.eye(N)
    for _ in range(30):
        actions = list(rng.choice(list(qs), 12))
        states, obs = network.simulate_trajectory(int(rng.integers(0, N)), qs, actions, rng, eye)
        b = np.eye(N)[states[0]]
        for t, (u, o) in enumerate(zip(actions, obs)):
            y, trials, post = network.expected_trials(b, u, qs, eye, o)
            (a1, a2), (c1, c2) = divmod(states[t], 9), divmod(states[t + 1], 9)
            np.testing.assert_allclose(y, [c1 - a1, c2 - a2], atol=1e-15)
            np.testing.assert_allclose(trials, [a1 < 8, a2 < 8], atol=1e-15)
            b = post


def test_expected_trials_match_true_counts_in_expectation():
    rng = np.random.default_rng(20240601)
    qs = {"gentle": 0.08, "aggressive": 0.25}
    C = random_likelihood(rng, smoothing=1e-2)
    b0 = np.zeros(N)
    b0[[0, 1]] = 0.75, 0.25
    true_y = np.zeros((2, 2))  # [class, panel]
    exp_y = np.zeros((2, 2))
    true_n = np.zeros((2, 2))
    exp_n = np.zeros((2, 2))
    classes = list(qs)
    for _ in range(150):
        actions = list(rng.choice(classes, 20))
        states, obs = network.simulate_trajectory(int(rng.choice(N, p=b0)), qs, actions, rng, C)
        f = network.Filter(b0, C, qs)
        for t, (u, o) in enumerate(zip(actions, obs)):
            y, trials, post = network.expected_trials(f.belief, u, qs, C, o)
            assert np.all((0 <= y) & (y <= trials) & (trials <= 1))
            np.testing.assert_allclose(post, f.step(u, o), atol=1e-12)
            k = classes.index(u)
            before, after = divmod(states[t], 9), divmod(states[t + 1], 9)
            true_y[k] += np.subtract(after, before)
            true_n[k] += np.less(before, 8)
            exp_y[k] += y
            exp_n[k] += trials
    # E[ sum E[y | o] ] = E[ sum y ] (tower property); deviations are O(sqrt(count))
    assert np.all(np.abs(exp_y - true_y) <= 5 * np.sqrt(true_y + 1) + 3), (exp_y, true_y)
    assert np.all(np.abs(exp_n - true_n) <= 5 * np.sqrt(true_n - true_y + 1) + 3)
    # and the fractional-count Beta posterior lands near the true rates
    for k, u in enumerate(classes):
        assert exp_y[k].sum() / exp_n[k].sum() == pytest.approx(qs[u], rel=0.25)


def test_expected_trials_errors():
    b = np.eye(N)[0]
    with pytest.raises(UsageError, match="impossible"):
        network.expected_trials(b, "gentle", 0.02, np.eye(N), network.state_index(3, 3))
    with pytest.raises(UsageError, match="probability"):
        network.expected_trials(b, "gentle", 2.0, np.eye(N), 0)


# ---- prediction ---------------------------------------------------------------------------------------
@FAST
@given(seed=st.integers(0, 2**32 - 1), horizon=st.integers(0, 8), k=st.integers(1, 3), varying=st.booleans())
def test_numpy_prediction_equals_pgmpy(seed, horizon, k, varying):
    rng = np.random.default_rng(seed)
    qs = random_qs(rng, k)
    p0 = rng.dirichlet(np.ones(N) * 0.2)
    policy = [random_policy(rng, k) for _ in range(horizon)] if varying else random_policy(rng, k)
    ours = network.predict(p0, qs, policy, horizon)
    ref = pgmpy_network.pgmpy_predict(p0, qs, policy, horizon)
    assert ours.marginals.shape == ref.shape == (horizon + 1, N)
    assert np.max(np.abs(ours.marginals - ref)) < 1e-12


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), horizon=st.integers(1, 40), k=st.integers(1, 3))
def test_prediction_is_a_distribution_and_damage_grows(seed, horizon, k):
    rng = np.random.default_rng(seed)
    qs = random_qs(rng, k)
    p0 = rng.dirichlet(np.ones(N) * 0.2)
    pred = network.predict(p0, qs, [random_policy(rng, k) for _ in range(horizon)], horizon)
    np.testing.assert_allclose(pred.marginals.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(pred.marginals >= -1e-15)
    np.testing.assert_allclose(pred.panel_marginals.sum(axis=2), 1.0, atol=1e-12)
    assert np.all(np.diff(pred.expected_damage, axis=0) >= -1e-12)
    assert np.all(np.diff(pred.failure_probability) >= -1e-12)


def test_policy_forms_agree_and_validate():
    rng = np.random.default_rng(8)
    p0 = rng.dirichlet(np.ones(N))
    pi = random_policy(rng, 2)
    as_dict = {"gentle": pi[0], "aggressive": pi[1]}
    a = network.predict(p0, QS_PAPER, pi, 5).marginals
    np.testing.assert_array_equal(a, network.predict(p0, QS_PAPER, as_dict, 5).marginals)
    np.testing.assert_array_equal(a, network.predict(p0, QS_PAPER, [pi] * 5, 5).marginals)
    np.testing.assert_array_equal(a, network.predict(p0, QS_PAPER, np.stack([pi] * 7), 5).marginals)
    with pytest.raises(UsageError, match="3 steps but the horizon is 5"):
        network.predict(p0, QS_PAPER, [pi] * 3, 5)
    with pytest.raises(UsageError, match="sum to 1 over classes"):
        network.predict(p0, QS_PAPER, np.full((2, N), 0.7), 5)
    with pytest.raises(UsageError, match="shape"):
        network.predict(p0, QS_PAPER, np.full((3, N), 1 / 3), 5)
    with pytest.raises(UsageError, match="unknown manoeuvre classes"):
        network.predict(p0, QS_PAPER, {"gentle": 1.0, "cruise": 0.0}, 5)


def _binomial_panel(start, q, t, levels=9):
    """Level of a panel after t steps at constant q: min(start + Binomial(t, q), levels - 1)."""
    k = np.arange(levels - start)
    out = np.zeros(levels)
    out[start:] = stats.binom.pmf(k, t, q)
    out[-1] += 1.0 - out.sum()
    return out


def test_paper_prediction_setting():
    """p0 = 75 % at [0, 0], 25 % at [0, 0.1]; q = 2 % / 10 %; 70 steps (the paper, section 4.6)."""
    p0 = np.zeros(N)
    p0[network.state_index(0, 0)] = 0.75
    p0[network.state_index(0, 1)] = 0.25
    i1, i2 = np.divmod(np.arange(N), 9)
    # a sensible state-dependent policy: aggressive while the wing is healthy, gentle once damaged
    cautious = np.where(np.maximum(i1, i2) >= 3, 0, 1)
    policy = np.stack([cautious == 0, cautious == 1]).astype(float)
    gentle = network.predict(p0, QS_PAPER, {"gentle": 1.0, "aggressive": 0.0}, 70)
    aggressive = network.predict(p0, QS_PAPER, {"gentle": 0.0, "aggressive": 1.0}, 70)
    mixed = network.predict(p0, QS_PAPER, policy, 70)
    for pred in (gentle, aggressive, mixed):
        assert pred.marginals.shape == (71, N)
        np.testing.assert_allclose(pred.marginals.sum(axis=1), 1.0, atol=1e-12)
        assert np.all(np.diff(pred.expected_damage, axis=0) >= -1e-15)
    # constant policy: each panel is an independent capped binomial
    for pred, q in ((gentle, 0.02), (aggressive, 0.10)):
        for t in (35, 70):
            z1 = _binomial_panel(0, q, t)
            z2 = 0.75 * _binomial_panel(0, q, t) + 0.25 * _binomial_panel(1, q, t)
            np.testing.assert_allclose(pred.panel_marginals[t, 0], z1, atol=1e-12)
            np.testing.assert_allclose(pred.panel_marginals[t, 1], z2, atol=1e-12)
    assert gentle.expected_damage[70] == pytest.approx([0.14, 0.165], abs=1e-3)
    # the state-dependent policy lies between the two extremes
    assert np.all(gentle.expected_damage[70] < mixed.expected_damage[70])
    assert np.all(mixed.expected_damage[70] < aggressive.expected_damage[70])
    assert aggressive.failure_probability[70] > mixed.failure_probability[70] > gentle.failure_probability[70]
    # z2 starts ahead, so it stays ahead in expectation
    assert np.all(mixed.expected_damage[:, 1] >= mixed.expected_damage[:, 0])
    # exact reference at the paper's snapshot times (one VE query each; the full 70-step
    # pgmpy_predict takes seconds and is timed in benchmarks/network.py)
    from pgmpy.inference import VariableElimination

    engine = VariableElimination(pgmpy_network.unroll(p0, QS_PAPER, 70, policy=policy))
    for t in (35, 70):
        ref = engine.query([f"D{t}"], show_progress=False).values
        assert np.max(np.abs(ref - mixed.marginals[t])) < 1e-12
