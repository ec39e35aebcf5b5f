"""The settings a mission is flown with, as one typed, validated, frozen object.

:class:`MissionSettings` is what :meth:`MonitorOptions.resolve <.options.MonitorOptions.resolve>`
makes of the options and the scenario, and what every part of the monitor reads. Its field
defaults are those of :mod:`twinguard.verifier.core.options` (the scenario's own defaults come in
through ``resolve``). The log's header stores :meth:`MissionSettings.to_dict` -- the dict the monitor
has always logged, key for key and in the same order -- and :meth:`MissionSettings.from_dict` reads
it back, validating every field and naming the one that is wrong."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Any, TypeGuard

from twinguard.verifier.core import risk
from twinguard.verifier.core.errors import LogError, UsageError, show_name
from twinguard.verifier.core.options import (
    DEFAULT_ALPHA,
    DEFAULT_EPSILON,
    DEFAULT_FAST_PATH,
    DEFAULT_GAP,
    DEFAULT_PLANNER,
    DEFAULT_PRECISION,
    DEFAULT_SEED,
    DEFAULT_THRESHOLD,
    MODES,
    PILOTS,
    PLANNERS,
    RISK_MEASURES,
    ROBUST,
    SENSING,
    check_credibility,
)

SOURCES = ("simulation", "stream")  # where a mission's observations come from
# the keys every logged settings dict has (the schema's "required"); the others have defaults
_REQUIRED = ("estimator", "alpha", "epsilon", "threshold", "mode", "steps", "precision", "sensing", "source", "seed")


class SettingError(UsageError):
    """A setting with a value it cannot take: ``setting`` names it, ``message`` says what is wrong
    without naming it (``must be ...``), so that each caller can name it its own way."""

    def __init__(self, setting: str, message: str, hint: str | None = None) -> None:
        self.setting = setting
        super().__init__(message, field=setting, hint=hint)

    def __reduce__(self) -> tuple[Any, ...]:
        return (SettingError, (self.setting, self.message, self.hint))


def _number(x: object) -> TypeGuard[float]:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _in(name: str, value: object, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> None:
    if not (_number(value) and (lo < value if lo_open else lo <= value) and (value < hi if hi_open else value <= hi)):
        left, right = "(" if lo_open else "[", ")" if hi_open else "]"
        raise SettingError(name, f"must be a number in {left}{lo:g}, {hi:g}{right}, got {value!r}")


def _rule(name: str, value: object, check: Callable[[float], object]) -> None:
    """``check(value)``: a rule written where it belongs (the risk measures', the options'), its
    words kept and its own naming of the setting left out."""
    if not _number(value):
        raise SettingError(name, f"must be a number, got {value!r}")
    try:
        check(value)
    except UsageError as e:
        raise SettingError(name, e.message.removeprefix(f"--{name} ").removeprefix(f"{name} "), e.hint) from None


def _one_of(name: str, value: object, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise SettingError(name, f"must be one of {', '.join(choices)}, got {value!r}")


@dataclass(frozen=True, kw_only=True)
class MissionSettings:
    """How one mission is flown: the risk measure and its levels, the threshold, the planning mode
    and planner, the step limit, and where the observations come from (a seeded simulation of an
    asset with damage probabilities ``true_q``, or a stream of observed transitions). Keyword
    arguments only; ``MonitorOptions(...).resolve(scenario, parameters)`` fills them from a
    scenario. Invalid values raise a :class:`SettingError` naming the setting."""

    estimator: str  # a risk measure of the posteriors, or robust (plans over the credible box)
    alpha: float = DEFAULT_ALPHA  # VaR / CVaR tail level
    epsilon: float = DEFAULT_EPSILON  # worst case = the (1 - epsilon) quantile
    threshold: float = DEFAULT_THRESHOLD  # p of P>=p [!crash U goal], checked at every step
    mode: str  # penalty or constrained
    steps: int  # at most this many manoeuvres
    precision: float = DEFAULT_PRECISION
    sensing: str  # exact, or strain (the digital twin estimates the damage)
    planner: str = DEFAULT_PLANNER
    fast_path: bool = DEFAULT_FAST_PATH
    gap: float = DEFAULT_GAP  # the largest logged gap that keeps the engine's fast path
    credibility: float | None = None  # robust only: the credible box's posterior mass
    source: str = SOURCES[0]  # simulation or stream
    observations: str | None = None  # stream: the JSON-lines file ("-": stdin)
    seed: int | None = DEFAULT_SEED  # simulation: the seed of its randomness (a stream may have none)
    true_q: Mapping[str, float] | None = field(default=None, hash=False)  # simulation: the asset's q
    pilot: str | None = None  # who proposes the manoeuvres (the shield decides): a built-in, a file, "-"
    pilot_seed: int | None = None  # the random pilot's seed (None: the mission's seed)

    def __post_init__(self) -> None:
        if self.true_q is not None:
            if not isinstance(self.true_q, Mapping):
                raise SettingError("true_q", f"must map parameters to probabilities, got {self.true_q!r}")
            for k, q in self.true_q.items():
                _in(f"true_q.{show_name(k)}", q, 0.0, 1.0)
            object.__setattr__(self, "true_q", MappingProxyType(dict(self.true_q)))
        _one_of("estimator", self.estimator, RISK_MEASURES + (ROBUST,))
        _rule("alpha", self.alpha, lambda a: risk.check_level("alpha", a))
        _rule("epsilon", self.epsilon, risk.check_epsilon)
        _in("threshold", self.threshold, 0.0, 1.0)
        _one_of("mode", self.mode, MODES)
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise SettingError("steps", f"must be a positive integer, got {self.steps!r}")
        _in("precision", self.precision, 0.0, 1.0, lo_open=True, hi_open=True)
        _one_of("sensing", self.sensing, SENSING)
        _one_of("planner", self.planner, PLANNERS)
        if not isinstance(self.fast_path, bool):
            raise SettingError("fast_path", f"must be true or false, got {self.fast_path!r}")
        _in("gap", self.gap, 0.0, 1.0)
        if self.estimator == ROBUST:
            _rule("credibility", self.credibility, check_credibility)
        elif self.credibility is not None:
            raise SettingError("credibility", "is for the robust estimator only")
        _one_of("source", self.source, SOURCES)
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0):
            raise SettingError("seed", f"must be an integer >= 0, got {self.seed!r}")
        if self.source == "stream":
            if not isinstance(self.observations, str):
                raise SettingError("observations", "must name the stream's file (source stream)")
            if self.true_q is not None:
                raise SettingError("true_q", "must be none for a stream: the asset is real")
        else:
            if self.observations is not None:
                raise SettingError("observations", "must be none for a simulation (source stream reads them)")
            if self.seed is None:
                raise SettingError("seed", "must be given for a simulation")
            if self.true_q is None:
                raise SettingError("true_q", "must give a simulation the true q of every parameter")
        self._check_pilot()

    def _check_pilot(self) -> None:
        if self.pilot is not None:
            if not isinstance(self.pilot, str) or not self.pilot:
                raise SettingError(
                    "pilot", f"must name a built-in pilot ({', '.join(PILOTS)}) or a file, got {self.pilot!r}"
                )
            if self.pilot == "-" and self.observations == "-":
                raise SettingError("pilot", "cannot read stdin: the observations come from there")
            if self.sensing != "exact":
                raise SettingError(
                    "pilot", "needs sensing exact: the shield carries its budget along the observed states"
                )
        if self.pilot_seed is not None:
            if isinstance(self.pilot_seed, bool) or not isinstance(self.pilot_seed, int) or self.pilot_seed < 0:
                raise SettingError("pilot_seed", f"must be an integer >= 0, got {self.pilot_seed!r}")
            if self.pilot != "random":
                raise SettingError("pilot_seed", "is for the random pilot only")

    def __reduce__(self) -> tuple[Any, ...]:  # a mapping proxy does not pickle: travel as the logged dict
        return (_restore, (self.to_dict(),))

    @property
    def simulated(self) -> bool:
        return self.source == "simulation"

    def to_dict(self) -> dict[str, Any]:
        """The settings as the log's header stores them: the keys, their order and their values as
        the monitor has always written them."""
        out: dict[str, Any] = {
            "estimator": self.estimator,
            "alpha": self.alpha,
            "epsilon": self.epsilon,
            "threshold": self.threshold,
            "mode": self.mode,
            "steps": self.steps,
            "precision": self.precision,
            "sensing": self.sensing,
            "planner": self.planner,
            "fast_path": self.fast_path,
            "gap": self.gap,
        }
        if self.estimator == ROBUST:
            out["credibility"] = self.credibility
        if self.source == "stream":
            out.update(source="stream", observations=self.observations, seed=self.seed, true_q=None)
        else:
            out.update(source="simulation", seed=self.seed, true_q=dict(self.true_q or {}))
        if self.pilot is not None:  # a mission without a pilot logs what it always has
            out.update(pilot=self.pilot, pilot_seed=self.pilot_seed)
        return out

    @classmethod
    def from_dict(cls, data: object, *, file: str | None = None, line: int | None = None) -> MissionSettings:
        """The settings a log's header stores (``file``/``line``: where, for the error), validated:
        a missing or wrong value is a LogError naming the field (``settings.NAME``). Keys this
        version does not know are ignored (readers ignore unknown fields)."""
        if not isinstance(data, Mapping):
            raise LogError(f"the settings must be a JSON object, got {type(data).__name__}", file=file, line=line)
        missing = [k for k in _REQUIRED if k not in data]
        if missing:
            raise LogError("is missing from the log's settings", file=file, line=line, field=f"settings.{missing[0]}")
        known = {f.name for f in fields(cls)}
        try:
            return cls(**{k: v for k, v in data.items() if k in known})
        except SettingError as e:
            raise LogError(e.message, file=file, line=line, field=f"settings.{e.setting}", hint=e.hint) from None

    def differences(self, logged: Mapping[str, object]) -> list[str]:
        """How a logged settings dict differs from these settings, one ``name: log X vs now Y`` per
        field that differs (none: the same settings)."""
        mine = self.to_dict()
        return [
            f"{k}: log {logged.get(k)!r} vs now {mine.get(k)!r}"
            for k in sorted(set(logged) | set(mine))
            if logged.get(k) != mine.get(k)
        ]


def _restore(data: dict[str, Any]) -> MissionSettings:
    return MissionSettings(**data)
