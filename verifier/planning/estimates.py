"""The value each parameter is instantiated with: a risk measure of its prior (or of a posterior
given instead), or a value fixed by the user."""

from __future__ import annotations

from typing import TYPE_CHECKING

from twinguard.verifier.core import risk
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.options import DEFAULT_ALPHA, DEFAULT_EPSILON, DEFAULT_ESTIMATOR, ROBUST, point_estimator

if TYPE_CHECKING:
    from twinguard.generator import Scenario


def estimates_for(
    scenario: Scenario | None,
    parameters: list[str],
    *,
    estimator: str | None = None,
    alpha: float | None = None,
    epsilon: float | None = None,
    fixed: dict[str, float] | None = None,
    posteriors: dict[str, risk.Beta] | None = None,
    source: str | None = None,
) -> dict[str, dict]:
    """Per parameter: its value, how it was obtained, the level, the prior and the posterior. Without
    a scenario (a PRISM file, named ``source``) there are no priors, and the default estimator is
    ``fixed`` -- or, where posteriors are given, the scenarios' default (CVaR)."""
    fixed, posteriors = fixed or {}, posteriors or {}
    settings = scenario.verify if scenario else None
    estimator = estimator or (settings.estimator if settings else (DEFAULT_ESTIMATOR if posteriors else "fixed"))
    alpha = alpha if alpha is not None else (settings.alpha if settings else DEFAULT_ALPHA)
    epsilon = epsilon if epsilon is not None else (settings.epsilon if settings else DEFAULT_EPSILON)
    unknown = sorted((set(fixed) | set(posteriors)) - set(parameters))
    if unknown:
        raise UsageError(
            f"{', '.join(unknown)} is not a parameter of this model",
            hint=f"parameters: {', '.join(parameters) or 'none'}",
        )
    out = {}
    for name in parameters:
        prior = None
        if scenario and name in scenario.parameters:
            p = scenario.parameters[name].prior
            prior = risk.Beta(p.alpha, p.beta)
        posterior = posteriors.get(name, prior)
        if name in fixed:
            value, how, level = fixed[name], "fixed", None
        elif estimator == "fixed" and scenario is None and name not in posteriors:
            flag = f"--{name.replace('_', '-')} Q or " if name in ("q_gen", "q_agg") else ""
            raise UsageError(
                f"{source or 'the PRISM file'} has no priors (only a scenario has them), so parameter "
                f"{name} needs a value",
                hint=f"give it with {flag}--param {name}=Q, or a posterior with --posterior "
                f"{name}=A:B and --estimator cvar|worst|map|mean|var",
            )
        elif estimator == "fixed":
            raise UsageError(
                f"estimator 'fixed' needs a value for {name}",
                hint=f"give --{name.replace('_', '-')} Q or --param {name}=Q",
            )
        elif posterior is None:
            raise UsageError(
                f"parameter {name} has no prior to estimate it from", hint=f"give its value with --param {name}=Q"
            )
        elif estimator == ROBUST:  # the point results next to the box are the CVaR plan's: say so
            value, how, level = risk.cvar(posterior, alpha), point_estimator(ROBUST), alpha
        else:
            value = risk.estimate(posterior, estimator, alpha=alpha, epsilon=epsilon)
            how = estimator
            level = alpha if estimator in ("cvar", "var") else (epsilon if estimator == "worst" else None)
        value, capped = _capped(scenario, name, float(value), given=name in fixed)
        out[name] = {
            "value": value,
            "estimator": how,
            "alpha": alpha,
            "epsilon": epsilon,
            "level": level,
            "prior": prior.as_dict() if prior else None,
            "posterior": posterior.as_dict() if posterior else None,
        }
        if capped:
            out[name]["capped"] = True
    return out


def _capped(scenario: Scenario | None, name: str, value: float, *, given: bool) -> tuple[float, bool]:
    """A growth law's scale above its cap (cap / max(growth)) would give a level a probability above
    the cap: an estimate is instantiated at the cap (as the monitor does), a given value is refused."""
    law = scenario.laws.get(name) if scenario is not None and hasattr(scenario, "laws") else None
    if law is None or law.form != "growth" or value <= law.scale_max:
        return value, False
    if given:
        raise UsageError(
            f"{name} = {value:g} is above its growth law's cap: the scale must be <= "
            f"cap / max(growth) = {law.scale_max:g}",
            hint=f"give {name} <= {law.scale_max:g}",
        )
    return law.scale_max, True
