"""The plain records a scenario is made of (priors, parameters, manoeuvres, damage, settings) and
the damage laws of the manoeuvre classes, with the PRISM terms the templates render from them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from twinguard.verifier.core import contract, options


@dataclass(frozen=True)
class Prior:
    """A Beta(alpha, beta) prior, optionally given by its mode (then alpha = 2, beta rounded)."""

    alpha: float
    beta: float
    mode: float | None = None


@dataclass(frozen=True)
class Parameter:
    name: str
    prior: Prior
    true_value: float | None = None
    family: str | None = None  # a band's parameter: the [parameters.NAME] it belongs to
    band: tuple[int, int] | None = None  # ... and its levels lo..hi
    # a simulated asset whose damage is banded while the model's is not (true_bands): (lo, hi, q)
    true_bands: tuple[tuple[int, int, float], ...] | None = None


@dataclass(frozen=True)
class DamageLaw:
    """How the damage probability of a manoeuvre class (the ``parameter`` manoeuvres name) depends
    on the level z of the panel it advances: ``q(z) = factors[z] * parameters[z]`` for z in
    0..failure_level-1. Every form is multilinear in the model's parameters.

    - invariant (the paper): one parameter, factor 1 at every level;
    - bands: one parameter per band of levels (``NAME_b0``, ``NAME_b1``, ...), factor 1;
    - growth: one parameter (the scale q), a known factor per level; the scale is capped at
      ``cap / max(factors)`` so that no level's probability exceeds ``cap`` (see :attr:`scale_max`).
    """

    name: str
    form: str
    parameters: tuple[str, ...]
    factors: tuple[float, ...]
    cap: float = 1.0

    @property
    def names(self) -> list[str]:
        """The model parameters of this class, each once, in level order."""
        return list(dict.fromkeys(self.parameters))

    @property
    def state_dependent(self) -> bool:
        return len(set(zip(self.parameters, self.factors))) > 1

    @property
    def scale_max(self) -> float:
        """The largest admissible parameter value: cap / max(factors) (1 for factors <= 1, cap 1)."""
        return min(1.0, self.cap / max(self.factors))

    def at(self, level: int) -> tuple[str, float]:
        """(parameter, factor) of a panel at ``level``: its damage probability is factor * parameter."""
        return self.parameters[level], self.factors[level]

    def segments(self) -> list[tuple[int, int, str, float]]:
        """Runs of consecutive levels with the same (parameter, factor): (lo, hi, parameter, factor)."""
        out: list[list] = []
        for z, (p, f) in enumerate(zip(self.parameters, self.factors)):
            if out and out[-1][2] == p and out[-1][3] == f:
                out[-1][1] = z
            else:
                out.append([z, z, p, f])
        return [tuple(s) for s in out]


@dataclass(frozen=True)
class Manoeuvre:
    name: str
    parameter: str
    cost: float
    move: int = 1  # model-specific step size (the collision model uses it)


@dataclass(frozen=True)
class Damage:
    initial: tuple[int, int]
    failure_level: int


@dataclass(frozen=True)
class VerifySettings:
    """A scenario's or a twin file's [verify]: each field's default is twinguard's
    (:mod:`twinguard.verifier.core.options`), the same for scenarios, twin files and PRISM files."""

    estimator: str = options.DEFAULT_ESTIMATOR
    alpha: float = options.DEFAULT_ALPHA
    epsilon: float = options.DEFAULT_EPSILON
    threshold: float = options.DEFAULT_THRESHOLD
    credibility: float = options.DEFAULT_CREDIBILITY  # the robust estimator's credible box holds this posterior mass


VERIFY_DEFAULTS = VerifySettings()  # each [verify] field's default where a file leaves it out


@dataclass(frozen=True)
class MonitorSettings:
    """[monitor]: how ``twinguard monitor`` flies the mission by default."""

    steps: int = 200  # at most this many manoeuvres
    seed: int | None = None  # simulation seed (the command line's --seed wins)
    mode: str = "penalty"
    sensing: str = "exact"  # exact: the damage state is observed; strain: estimated from sensors
    trials: str = "per_panel"  # per_panel: a Bernoulli trial per panel and step; per_step: one per step


def _num(v: float) -> int | float:
    """Render integral floats as integers (PRISM accepts both; integers read better)."""
    return int(v) if float(v).is_integer() else float(v)


def invariant_law(name: str, failure_level: int) -> DamageLaw:
    return DamageLaw(name, "invariant", (name,) * failure_level, (1.0,) * failure_level)


def _level_guard(var: str, lo: int, hi: int, failure_level: int) -> str:
    if lo == 0 and hi == failure_level - 1:
        return ""
    if lo == hi:
        return f" & {var}={lo}"
    if lo == 0:
        return f" & {var}<={hi}"
    if hi == failure_level - 1:
        return f" & {var}>={lo}"
    return f" & {var}>={lo} & {var}<={hi}"


def _term(parameter: str, factor: float) -> str:
    return parameter if factor == 1 else f"{_num(factor)}*{parameter}"


def _runs(law: DamageLaw, initial: int) -> list[tuple[int, int, str, float]]:
    """The law's runs of levels that a panel starting at ``initial`` can reach (levels never fall)."""
    return [r for r in law.segments() if r[1] >= initial]


def wing_terms(law: DamageLaw, damage: Damage) -> dict[str, Any]:
    """What the wing-damage macro needs of a manoeuvre's law: per panel, one command per run of
    levels the panel can reach (its guard on the panel's level, empty for a state-invariant law,
    and its probability term), and the term at the last level below failure (the failure cost's
    factor)."""
    fl = damage.failure_level

    def per_panel(var: str, initial: int) -> list[dict[str, str]]:
        return [{"guard": _level_guard(var, lo, hi, fl), "p": _term(p, f)} for lo, hi, p, f in _runs(law, initial)]

    return {
        "panel1": per_panel(contract.DAMAGE[0], damage.initial[0]),
        "panel2": per_panel(contract.DAMAGE[1], damage.initial[1]),
        "p_last": _term(*law.at(fl - 1)),
    }


def used_parameters(laws: dict[str, DamageLaw], manoeuvres, damage: Damage) -> list[str]:
    """The model parameters the manoeuvres' laws use at levels the panels can reach (a band below
    the initial damage is never flown: the model does not declare it), each once, in order."""
    out: list[str] = []
    for m in manoeuvres:
        law = laws.get(m.parameter) or invariant_law(m.parameter, damage.failure_level)
        reach = {r[2] for z in damage.initial for r in _runs(law, z)}
        out += [p for p in law.names if p in reach and p not in out]
    return out
