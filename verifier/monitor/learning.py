"""What the mission learns (the paper, section 3): the Beta posteriors of the manoeuvre classes,
their conjugate update from one step's Bernoulli trials, and the risk estimates that instantiate the
model. A step is one trial per panel (a crash before panel 2's sub-step leaves panel 2 untried); with
state-dependent damage each trial goes to the band its panel was in before the step, with a growth
law's factor (see :mod:`twinguard.verifier.monitor.loop`)."""

from __future__ import annotations

import numpy as np

from twinguard.generator import Scenario
from twinguard.verifier.core import risk
from twinguard.verifier.core.options import ROBUST

from .settings import MissionSettings

__all__ = ["estimates_of", "priors_of", "update", "level_counts"]


def estimates_of(
    posteriors: dict[str, risk.Beta], settings: MissionSettings, caps: dict[str, float] | None = None
) -> dict[str, float]:
    """The risk estimate of every posterior; a growth law's scale is capped (``caps``: parameter ->
    cap / max(growth), so that no level's probability exceeds the law's cap)."""
    point = "cvar" if settings.estimator == ROBUST else settings.estimator  # robust: plans over the box
    est = {
        k: float(risk.estimate(d, point, alpha=settings.alpha, epsilon=settings.epsilon)) for k, d in posteriors.items()
    }
    for k, cap in (caps or {}).items():
        if k in est:
            est[k] = min(est[k], float(cap))
    return est


def priors_of(scenario: Scenario, parameters: list[str]) -> dict[str, risk.Beta]:
    return {p: risk.Beta(scenario.parameters[p].prior.alpha, scenario.parameters[p].prior.beta) for p in parameters}


def update(posteriors: dict[str, risk.Beta], obs: dict) -> dict[str, risk.Beta]:
    """The conjugate update of one step's trials, one at a time (panel 1 first).

    A state-dependent class names the parameter of each trial (``trial_parameters``: the band the
    panel was in before the step) and, for a growth law, its factor g (``trial_factors``): a trial
    of probability g*q counts as Be(a + y, b + g*(w - y)) -- exact for the successes, and for the
    failures the small-q approximation (1 - g*q) ~ (1 - q)^g; g = 1 is the exact conjugate update."""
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
