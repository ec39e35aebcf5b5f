"""Risk measures of Beta posteriors and the conjugate update."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, stats

from twinguard.verifier.core import risk
from twinguard.verifier.core.errors import UsageError

# reference values at alpha = 0.25 (../shared/notes/twin-facts.md, and the paper's priors)
REFERENCE = [
    ((2, 66), 0.039684, 0.057708),
    ((2, 20), 0.123153, 0.174518),
    ((2, 14), 0.169651, 0.236924),
    ((2, 5), 0.389479, 0.506288),
]


@pytest.mark.parametrize("ab,var,cvar", REFERENCE)
def test_reference_values(ab, var, cvar):
    d = risk.Beta(*ab)
    assert risk.var(d, 0.25) == pytest.approx(var, abs=5e-7)
    assert risk.cvar(d, 0.25) == pytest.approx(cvar, abs=5e-7)


def test_map_and_mean():
    d = risk.Beta(2, 14)
    assert risk.map_estimate(d) == pytest.approx(1 / 14)
    assert risk.mean(d) == pytest.approx(2 / 16)


shapes = st.floats(0.3, 200.0, allow_nan=False)
levels = st.floats(0.01, 1.0)


@settings(max_examples=200, deadline=None)
@given(a=shapes, b=shapes, alpha=levels)
def test_cvar_dominates_var_and_mean(a, b, alpha):
    d = risk.Beta(a, b)
    c = risk.cvar(d, alpha)
    assert c >= risk.var(d, alpha) - 1e-12
    assert c >= risk.mean(d) - 1e-12
    assert 0.0 <= c <= 1.0


@settings(max_examples=40, deadline=None)
@given(a=st.floats(0.8, 60.0), b=st.floats(0.8, 60.0), alpha=st.floats(0.05, 0.95))
def test_cvar_closed_form_equals_numerical_integration(a, b, alpha):
    d = risk.Beta(a, b)
    v = risk.var(d, alpha)
    num, _ = integrate.quad(lambda q: q * stats.beta.pdf(q, a, b), v, 1.0, epsabs=1e-13, limit=200)
    assert risk.cvar(d, alpha) == pytest.approx(num / alpha, rel=1e-6, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(a=shapes, b=shapes, e1=st.floats(0.001, 0.5), e2=st.floats(0.001, 0.5))
def test_worst_case_is_monotone_in_epsilon(a, b, e1, e2):
    d = risk.Beta(a, b)
    lo, hi = sorted((e1, e2))
    assert risk.worst(d, lo) >= risk.worst(d, hi) - 1e-12


@settings(max_examples=200, deadline=None)
@given(a=shapes, b=shapes, trials=st.lists(st.integers(0, 1), max_size=60))
def test_sequential_update_equals_batch_update(a, b, trials):
    prior = risk.Beta(a, b)
    seq = risk.posterior(prior, trials)
    batch = prior.update_many(sum(trials), len(trials))
    assert math.isclose(seq.a, batch.a) and math.isclose(seq.b, batch.b)
    assert seq.a == pytest.approx(a + sum(trials)) and seq.b == pytest.approx(b + len(trials) - sum(trials))


def test_bad_inputs():
    with pytest.raises(UsageError):
        risk.Beta(0, 1)
    with pytest.raises(UsageError):
        risk.Beta(1, 1).update(2)
    with pytest.raises(UsageError):
        risk.cvar(risk.Beta(2, 3), 0.0)
    with pytest.raises(UsageError, match="unknown estimator"):
        risk.estimate(risk.Beta(2, 3), "guess")


@settings(max_examples=300, deadline=None)
@given(a=st.floats(0.05, 5000), b=st.floats(0.05, 5000), level=st.floats(1e-6, 0.999999))
def test_the_quantiles_are_scipy_stats_beta_quantiles(a, b, level):
    """VaR and the worst case use scipy.special's betaincinv (scipy.stats costs a second to import);
    they must be scipy.stats.beta.ppf to the last bit, or every estimate, report and stored mission
    log would move."""
    d = risk.Beta(a, b)
    assert risk.var(d, level) == float(stats.beta.ppf(1.0 - level, a, b))
    if level <= 0.5:
        assert risk.worst(d, level) == float(stats.beta.ppf(1.0 - level, a, b))
    assert risk.quantile(d, level) == float(stats.beta.ppf(level, a, b))
    assert risk.upper_quantile(d, level) == float(stats.beta.isf(level, a, b))
    assert risk.cdf(d, level) == float(stats.beta.cdf(level, a, b))
