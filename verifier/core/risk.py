"""Risk estimates of Beta posteriors (the paper, section 3.2) and the conjugate Beta update.

For Q ~ Beta(a, b) and an upper-tail level alpha (the paper uses alpha = 0.25):

* MAP  = (a - 1) / (a + b - 2)                      (a, b > 1; the boundary mode otherwise)
* mean = a / (a + b)
* VaR  = F^{-1}(1 - alpha)                          the (1 - alpha)-quantile
* CVaR = E[Q | Q >= VaR] = mean * (1 - I_VaR(a + 1, b)) / alpha     (closed form)
* worst = F^{-1}(1 - epsilon)                       a high quantile standing for the worst case
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from .errors import UsageError
from .options import RISK_MEASURES


def _special():
    """scipy.special, imported at the first risk measure (40 ms that a verify at given values of
    the parameters never needs); not scipy.stats: a second to import, and beta.ppf is betaincinv."""
    from scipy import special

    return special


@dataclass(frozen=True)
class Beta:
    a: float
    b: float

    def __post_init__(self):
        if not (self.a > 0 and self.b > 0):
            raise UsageError(f"Beta parameters must be > 0, got Be({self.a}, {self.b})")

    def update(self, y: int) -> Beta:
        """One Bernoulli trial y in {0, 1}: Be(a, b) -> Be(a + y, b + 1 - y)."""
        if y not in (0, 1):
            raise UsageError(f"a Bernoulli trial is 0 or 1, got {y!r}")
        return Beta(self.a + y, self.b + 1 - y)

    def update_many(self, successes: float, trials: float) -> Beta:
        """Batch conjugate update with k successes out of n trials (expected counts allowed)."""
        if trials < 0 or not 0 <= successes <= trials:
            raise UsageError(f"need 0 <= successes <= trials, got {successes} of {trials}")
        return Beta(self.a + successes, self.b + trials - successes)

    def as_dict(self) -> dict:
        return {"alpha": self.a, "beta": self.b}


def quantile(d: Beta, q: float) -> float:
    """The q quantile of d (scipy.stats.beta.ppf, bit for bit)."""
    return float(_special().betaincinv(d.a, d.b, q))


def upper_quantile(d: Beta, tail: float) -> float:
    """The value exceeded with probability ``tail`` (scipy.stats.beta.isf, bit for bit): no 1 - q
    rounding for a small tail."""
    return float(_special().betainccinv(d.a, d.b, tail))


def cdf(d: Beta, x: float) -> float:
    """P(Q <= x) under d (scipy.stats.beta.cdf, bit for bit)."""
    return float(_special().betainc(d.a, d.b, x))


def map_estimate(d: Beta) -> float:
    if d.a > 1 and d.b > 1:
        return (d.a - 1) / (d.a + d.b - 2)
    if d.a <= 1 and d.b > 1:
        return 0.0
    if d.b <= 1 and d.a > 1:
        return 1.0
    return d.a / (d.a + d.b)  # bimodal or uniform: no unique mode; fall back to the mean


def mean(d: Beta) -> float:
    return d.a / (d.a + d.b)


def var(d: Beta, alpha: float) -> float:
    check_level("alpha", alpha)
    return quantile(d, 1.0 - alpha)


def cvar(d: Beta, alpha: float) -> float:
    """Upper-tail CVaR at level alpha, in closed form."""
    check_level("alpha", alpha)
    if alpha == 1.0:
        return mean(d)
    v = var(d, alpha)
    tail = _special().betaincc(d.a + 1.0, d.b, v)  # P_{Be(a+1,b)}(Q >= VaR), no 1 - I cancellation
    # CVaR >= VaR holds exactly; where the tail sits within ~1e-9 of 1 the closed form loses the
    # last digits to rounding, so the bound is enforced explicitly.
    return float(min(1.0, max(v, mean(d) * tail / alpha)))


def worst(d: Beta, epsilon: float) -> float:
    check_epsilon(epsilon)
    return quantile(d, 1.0 - epsilon)


def check_epsilon(epsilon: float) -> None:
    """The worst case's epsilon: in (0, 0.5] (an upper quantile)."""
    if not 0.0 < epsilon <= 0.5:
        raise UsageError(f"epsilon must lie in (0, 0.5] (the worst case is an upper quantile), got {epsilon}")


def check_level(name: str, level: float) -> None:
    """A tail level (VaR / CVaR alpha): in (0, 1]."""
    if not 0.0 < level <= 1.0:
        raise UsageError(f"{name} must lie in (0, 1], got {level}")


def estimate(d: Beta, estimator: str, *, alpha: float = 0.25, epsilon: float = 0.01) -> float:
    """The point value a risk measure assigns to a Beta posterior."""
    if estimator == "cvar":
        return cvar(d, alpha)
    if estimator == "var":
        return var(d, alpha)
    if estimator == "map":
        return map_estimate(d)
    if estimator == "mean":
        return mean(d)
    if estimator == "worst":
        return worst(d, epsilon)
    raise UsageError(f"unknown estimator {estimator!r}", hint=f"use one of {', '.join(RISK_MEASURES)}")


def posterior(prior: Beta, trials: Iterable[int]) -> Beta:
    """Sequential conjugate updates of a prior with Bernoulli trials."""
    d = prior
    for y in trials:
        d = d.update(y)
    return d
