"""What the mission learns (the paper, section 3): the Beta posteriors of the parameters, their
update from each step's Bernoulli trials (the model's own, :mod:`.steps`), and the risk estimates
that instantiate the model.

:class:`Learner` keeps, per parameter, the exact counts of every observation so far -- successes,
and failures each weighted by its factor (1, or a growth law's g) -- and its posterior is
Be(a + successes, b + failures), each sum rounded once: the closed-form update of the whole path,
the same whatever the order or the grouping of the steps. A sensed step's expected counts
(``trial_weights``, strain sensing) are added one trial at a time (:func:`update`)."""

from __future__ import annotations

from collections.abc import Mapping
from fractions import Fraction

import numpy as np

from twinguard.generator import MissionSource
from twinguard.verifier.core import risk
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.options import point_estimator

from .settings import MissionSettings

__all__ = ["Learner", "estimates_of", "point_estimates", "learning_rules", "priors_of", "update", "level_counts"]

PER_STEP = "per_step: the paper's count, one trial a step (1 if the damage changed), not the model's likelihood"
SENSED = "expected counts: strain sensing, the twin filter's two-slice posterior (exact for exact observations)"


def learning_rules(mm, settings: MissionSettings) -> dict[str, str]:
    """Per parameter, the rule its posterior follows (the log's header): the model's own
    (:mod:`.steps`: conjugate, or the growth approximation), or a scenario's count."""
    rules = mm.learning
    if settings.sensing == "strain":
        return {k: SENSED for k in rules}
    if mm.twin is None and mm.scenario.monitor.trials == "per_step":
        return {k: PER_STEP for k in rules}
    return rules


class Learner:
    """A mission's posteriors: the priors and the exact counts of the observations so far."""

    def __init__(self, priors: Mapping[str, risk.Beta]):
        self.priors = dict(priors)
        self.successes: dict[str, int] = {}
        self.failures: dict[str, Fraction] = {}
        self.posteriors: dict[str, risk.Beta] = dict(priors)

    def copy(self) -> Learner:
        out = Learner(self.priors)
        out.successes, out.failures, out.posteriors = dict(self.successes), dict(self.failures), dict(self.posteriors)
        return out

    def observe(self, obs: dict) -> dict[str, risk.Beta]:
        """Learn one observation record; the posteriors after it."""
        if obs.get("trial_weights") is not None:  # expected counts of a sensed step
            self.posteriors = update(self.posteriors, obs)
            return dict(self.posteriors)
        params = obs.get("trial_parameters")
        factors = obs.get("trial_factors")
        touched = []
        for i, y in enumerate(obs["trials"]):
            p = params[i] if params is not None else obs["parameter"]
            if p not in self.priors:
                raise UsageError(f"a trial of {p!r}, which is not a parameter of the model")
            if y == 1:
                self.successes[p] = self.successes.get(p, 0) + 1
            elif y == 0:
                g = Fraction(float(factors[i])) if factors is not None else Fraction(1)
                self.failures[p] = self.failures.get(p, Fraction(0)) + g
            else:
                raise UsageError(f"a Bernoulli trial is 0 or 1, got {y!r}")
            touched.append(p)
        for p in dict.fromkeys(touched):
            prior = self.priors[p]
            self.posteriors[p] = risk.Beta(
                float(Fraction(prior.a) + self.successes.get(p, 0)),
                float(Fraction(prior.b) + self.failures.get(p, Fraction(0))),
            )
        return dict(self.posteriors)

    def after(self, obs: dict) -> dict[str, risk.Beta]:
        """The posteriors ``obs`` would give, without learning it."""
        return self.copy().observe(obs)


def estimates_of(
    posteriors: dict[str, risk.Beta], settings: MissionSettings, caps: dict[str, float] | None = None
) -> dict[str, float]:
    """The risk estimate of every posterior; a growth law's scale is capped (``caps``: parameter ->
    cap / max(growth), so that no level's probability exceeds the law's cap)."""
    return point_estimates(posteriors, settings.estimator, settings.alpha, settings.epsilon, caps)


def point_estimates(
    posteriors: Mapping[str, risk.Beta],
    estimator: str,
    alpha: float,
    epsilon: float,
    caps: Mapping[str, float] | None = None,
) -> dict[str, float]:
    """:func:`estimates_of` with the estimator's settings given one by one (``predict`` of a
    twin, which has no mission settings): robust gives its logged point, CVaR's."""
    point = point_estimator(estimator)  # robust: plans over the box, logs CVaR
    est = {k: float(risk.estimate(d, point, alpha=alpha, epsilon=epsilon)) for k, d in posteriors.items()}
    for k, cap in (caps or {}).items():
        if k in est:
            est[k] = min(est[k], float(cap))
    return est


def priors_of(scenario: MissionSource, parameters: list[str]) -> dict[str, risk.Beta]:
    return {p: risk.Beta(scenario.parameters[p].prior.alpha, scenario.parameters[p].prior.beta) for p in parameters}


def update(posteriors: dict[str, risk.Beta], obs: dict) -> dict[str, risk.Beta]:
    """The conjugate update of one step's trials, one at a time (panel 1 first).

    A state-dependent class names the parameter of each trial (``trial_parameters``: the band the
    panel was in before the step) and, for a growth law, its factor g (``trial_factors``): a trial
    of probability g*q counts as Be(a + y, b + g*(w - y)) -- exact for the successes, and for the
    failures the growth approximation (1 - g*q) ~ (1 - q)^g, g > 1, whose estimates are never below
    the exact posterior's (:mod:`.steps`); g = 1 is the exact conjugate update."""
    out = dict(posteriors)
    weights = obs.get("trial_weights")
    params = obs.get("trial_parameters")
    factors = obs.get("trial_factors")
    for i, y in enumerate(obs["trials"]):
        p = params[i] if params is not None else obs["parameter"]
        f = float(factors[i]) if factors is not None else 1.0
        if f != 1.0:
            w = weights[i] if weights is not None else 1.0
            out[p] = out[p].update_many(y, y + f * (w - y))
        else:
            out[p] = out[p].update_many(y, weights[i]) if weights is not None else out[p].update(y)
    return out


def level_counts(law, successes, weights) -> dict:
    """A state-dependent class's expected counts (2 x levels-1, by panel and level before the step)
    summed over each run of levels with one (parameter, factor): the trials of the observation,
    panel 1 first, runs with no weight left out."""
    out: dict[str, list] = {"trials": [], "trial_weights": [], "trial_parameters": [], "trial_factors": []}
    for panel in range(2):
        for lo, hi, p, f in law.segments():
            w = float(np.sum(weights[panel][lo : hi + 1]))
            if w <= 0.0:
                continue
            out["trials"].append(min(float(np.sum(successes[panel][lo : hi + 1])), w))
            out["trial_weights"].append(w)
            out["trial_parameters"].append(p)
            out["trial_factors"].append(float(f))
    if all(f == 1.0 for f in out["trial_factors"]):
        del out["trial_factors"]
    return out
