"""The growth approximation (:mod:`twinguard.verifier.monitor.steps`): a failure of probability
1 - g*q, g > 1, is learned as g failures of q -- the likelihood (1 - q)^g in place of 1 - g*q.

Checked against an independent computation: the exact posterior, prior x q^k x (1 - q)^m x
prod (1 - g_j q), integrated numerically (scipy's quad, its support [0, 1/g]). The approximate
posterior is the exact one times (1 - q)^g / (1 - g q) per such failure, a ratio increasing in q
for g > 1, so it dominates the exact posterior in the likelihood-ratio order: its mean, VaR,
CVaR and worst case are never below the exact posterior's (conservative for a damage
probability), and they agree to first order in q. A factor g < 1 would make them lower: such a
model is refused at start."""

from __future__ import annotations

import math

import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, optimize

from twinguard.verifier.api.mission import mission_target
from twinguard.verifier.cli import main
from twinguard.verifier.core import risk
from twinguard.verifier.monitor import MissionModel
from twinguard.verifier.monitor.learning import Learner
from twinguard.verifier.monitor.observe import observation
from twinguard.verifier.monitor.steps import APPROXIMATE

ALPHA, EPSILON = 0.25, 0.01


class Exact:
    """The exact posterior of q under a Be(a, b) prior after k successes (each ``g q`` or ``q``),
    m plain failures (1 - q) and failures ``1 - g_j q`` (``grown``), by numerical integration."""

    def __init__(self, a: float, b: float, k: int, m: int, grown: list[float]):
        self.hi = 1.0 / max([1.0, *grown])
        self.log_f = lambda q: (
            (a - 1 + k) * math.log(q) + (b - 1 + m) * math.log1p(-q) + sum(math.log1p(-g * q) for g in grown)
        )
        # normalise at the mode's height: the integrals stay O(1)
        peak = optimize.minimize_scalar(
            lambda q: -self.log_f(q), bounds=(1e-12, self.hi * (1 - 1e-12)), method="bounded"
        )
        self.top, self.mode = -peak.fun, float(peak.x)
        # beyond where the density is below e^-80 of its peak nothing is left to integrate
        end = self.hi * (1 - 1e-12)
        if self.log_f(end) - self.top < -80:
            end = optimize.brentq(lambda q: self.log_f(q) - self.top + 80, self.mode, end)
        self.hi = end
        self.z = self._integral(lambda q: 1.0, 0.0, self.hi)

    def _density(self, q: float) -> float:
        return math.exp(self.log_f(q) - self.top) if 0.0 < q <= self.hi else 0.0

    def _integral(self, h, lo: float, hi: float) -> float:
        inner = [self.mode] if lo + 1e-6 * hi < self.mode < hi * (1 - 1e-6) else None
        f = lambda q: h(q) * self._density(q)
        return integrate.quad(f, lo, hi, points=inner, epsabs=1e-15, epsrel=1e-11, limit=400)[0]

    def tail(self, x: float) -> float:
        if x >= self.hi * (1 - 1e-9):  # the last 1e-9 of the support: nothing left to integrate
            return 0.0
        return self._integral(lambda q: 1.0, x, self.hi) / self.z

    def mean(self) -> float:
        return self._integral(lambda q: q, 0.0, self.hi) / self.z

    def upper_quantile(self, tail: float) -> float:
        return optimize.brentq(lambda x: self.tail(x) - tail, 1e-14, self.hi * (1 - 1e-9), xtol=1e-15, rtol=1e-13)

    def cvar(self, alpha: float) -> float:
        v = self.upper_quantile(alpha)
        return self._integral(lambda q: q, v, self.hi) / self.z / alpha


def _growth_model(tmp_path):
    """A drive of n = 0..6 steps; each step damages (probability 2*p) or not (1 - 2*p); three
    damages crash the asset. Every failure is a growth factor 1 - 2*p."""
    text = (
        "mdp\nconst double p;\nmodule m\n  n : [0..6] init 0;\n  d : [0..3] init 0;\n"
        "  [go] n<6 & d<3 -> 2*p : (n'=n+1) & (d'=d+1) + 1-2*p : (n'=n+1);\n"
        "  [slow] n<6 & d<3 -> (n'=n+1);\n"
        "  [stop] n=6 | d=3 -> true;\nendmodule\n"
        'label "goal" = n=6 & d<3;\nlabel "crash" = d=3;\n'
        'rewards "cost"\n  [go] true : 1;\n  [slow] true : 3;\n  [stop] d=3 : 100;\nendrewards\n'
    )
    model = tmp_path / "growth.prism"
    model.write_text(text)
    return model


def test_the_monitors_growth_posterior_bounds_the_exact_one_from_above(tmp_path):
    a0, b0 = 2.0, 40.0
    mm = MissionModel(mission_target(_growth_model(tmp_path), posteriors={"p": (a0, b0)}), tmp_path)
    assert mm.learning == {"p": APPROXIMATE}
    learner = Learner({"p": risk.Beta(a0, b0)})
    s, outcomes = mm.init, [0, 1, 0, 0, 0, 1]  # two damages, four undamaged steps
    for y in outcomes:
        v = mm.valuation(s)
        nxt = mm.built.state_index({"n": v["n"] + 1, "d": v["d"] + y})
        obs = observation(mm, s, mm.choices(s)["go"], nxt, None, None)
        assert obs["trials"] == [y] and obs.get("trial_factors", [1.0]) == [2.0]
        learner.observe(obs)
        s = nxt
    post = learner.posteriors["p"]
    k, grown = sum(outcomes), [2.0] * (len(outcomes) - sum(outcomes))
    assert (post.a, post.b) == (a0 + k, b0 + sum(grown))  # g failures per failure 1 - g*p
    exact = Exact(a0, b0, k, 0, grown)
    pairs = [
        (risk.mean(post), exact.mean()),
        (risk.var(post, ALPHA), exact.upper_quantile(ALPHA)),
        (risk.cvar(post, ALPHA), exact.cvar(ALPHA)),
        (risk.worst(post, EPSILON), exact.upper_quantile(EPSILON)),
    ]
    for approx, truth in pairs:
        assert approx >= truth * (1 - 1e-9)  # conservative: never below the exact posterior's
        assert approx <= truth * 1.05  # and close at small q: the two agree to first order


@settings(max_examples=25, deadline=None)
@given(
    a=st.floats(1.0, 6.0),
    b=st.floats(5.0, 80.0),
    k=st.integers(0, 4),
    m=st.integers(0, 6),
    grown=st.lists(st.floats(1.0, 4.0), min_size=1, max_size=6),
)
def test_counting_g_failures_never_lowers_an_estimate(a, b, k, m, grown):
    """Property: for any prior, counts and factors g >= 1, Be(a + k, b + m + sum g) dominates the
    exact posterior: mean, VaR, CVaR and the worst case at least the exact ones."""
    post = risk.Beta(a + k, b + m + sum(grown))
    exact = Exact(a, b, k, m, grown)
    assert risk.mean(post) >= exact.mean() * (1 - 1e-8)
    assert risk.var(post, ALPHA) >= exact.upper_quantile(ALPHA) * (1 - 1e-8)
    assert risk.cvar(post, ALPHA) >= exact.cvar(ALPHA) * (1 - 1e-8)
    assert risk.worst(post, EPSILON) >= exact.upper_quantile(EPSILON) * (1 - 1e-8)


def test_with_g_below_1_the_count_would_be_optimistic_and_the_model_is_refused(tmp_path):
    # the independent computation first: counted as g = 0.5 failures, the estimate is too low
    exact, post = Exact(2.0, 10.0, 0, 0, [0.5] * 6), risk.Beta(2.0, 10.0 + 3.0)
    assert risk.cvar(post, ALPHA) < exact.cvar(ALPHA) and risk.mean(post) < exact.mean()
    model = _growth_model(tmp_path)
    model.write_text(model.read_text().replace("2*p", "0.5*p"))
    out = tmp_path / "m.jsonl"
    r = CliRunner().invoke(
        main, ["monitor", str(model), "--posterior", "p=2:10", "--true-param", "p=0.1", "--log", str(out)]
    )
    assert r.exit_code == 2 and "Traceback" not in r.output, r.output
    assert "from state (n=0, d=0) by [go] to (n=1, d=0)" in r.output
    assert "g = 0.5 < 1" in r.output and "command: [go]" in r.output
    assert not out.exists()


@pytest.mark.parametrize("g", [1.0])
def test_g_equal_1_is_the_exact_conjugate_update(g):
    post, exact = risk.Beta(2.0 + 1, 20.0 + 3 * g), Exact(2.0, 20.0, 1, 0, [g] * 3)
    assert risk.mean(post) == pytest.approx(exact.mean(), rel=1e-9)
    assert risk.cvar(post, ALPHA) == pytest.approx(exact.cvar(ALPHA), rel=1e-7)
