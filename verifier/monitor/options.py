"""What a mission is flown with: the command line's options resolved against the scenario (and, on
resume, the log's own settings) into :class:`~.settings.MissionSettings`."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from twinguard.generator import MissionSource
from twinguard.generator.twin import PRISM_KIND
from twinguard.verifier.core.errors import UsageError, show_names
from twinguard.verifier.core.missionlog import has_complete_line, read_log
from twinguard.verifier.core.options import (
    DEFAULT_CREDIBILITY,
    DEFAULT_FAST_PATH,
    DEFAULT_GAP,
    DEFAULT_PLANNER,
    DEFAULT_PRECISION,
    DEFAULT_SEED,
    RISK_MEASURES,
    ROBUST,
    check_probability,
)

from .settings import MissionSettings, SettingError


@dataclass
class MonitorOptions:
    """What the command line may set; ``None`` takes the scenario's value (or the log's on resume)."""

    estimator: str | None = None
    alpha: float | None = None
    epsilon: float | None = None
    threshold: float | None = None
    mode: str | None = None
    steps: int | None = None
    seed: int | None = None  # None: [monitor] seed, else DEFAULT_SEED (a simulation)
    true_q: dict[str, float] = field(default_factory=dict)  # overrides the scenario's `true`
    observations: str | None = None  # a JSONL file or "-" (stdin): a live stream instead of simulation
    sensing: str | None = None
    precision: float = DEFAULT_PRECISION
    planner: str | None = None  # engine (default) or storm
    fast_path: bool | None = None  # the engine's pipelined decisions (default on)
    gap: float | None = None  # the largest logged gap that keeps the fast path
    credibility: float | None = None  # robust: the credible box's posterior mass
    pilot: str | None = None  # a pilot proposes, the shield decides: a built-in, a file or - (stdin)
    pilot_seed: int | None = None  # --pilot random: its seed (None: the mission's seed)

    def resolve(self, scenario: MissionSource, parameters: list[str]) -> MissionSettings:
        """The effective settings: each option given, else the scenario's value (the log's header
        stores them, :meth:`MissionSettings.to_dict`)."""
        v, m = scenario.verify, scenario.monitor
        est = self.estimator or v.estimator
        if est not in RISK_MEASURES + (ROBUST,):
            raise UsageError(
                f"the monitor estimates q from its posterior; estimator {est!r} cannot",
                hint=f"use one of {', '.join(RISK_MEASURES + (ROBUST,))}",
            )
        twin = scenario.model == PRISM_KIND  # a PRISM model's twin, not a scenario
        missing = [p for p in parameters if p not in scenario.parameters]
        if missing:
            where = scenario.path or "the command line"
            raise UsageError(
                f"parameter(s) {', '.join(missing)} have no prior in {where}",
                hint=(
                    "give each a prior with --posterior NAME=A:B (or [parameters.NAME] prior in a --twin "
                    "file), or a value with --param NAME=Q"
                    if twin
                    else "give each [parameters.NAME] a prior"
                ),
            )
        unknown = sorted(set(scenario.parameters) - set(parameters))
        if twin and unknown:
            raise UsageError(
                f"{', '.join(unknown)} is not a parameter of the model",
                hint=f"parameters: {', '.join(parameters) or 'none'}",
            )
        credibility = None
        if est == ROBUST:  # plans over the credible box; the logged point estimates are CVaR's
            c = self.credibility if self.credibility is not None else getattr(v, "credibility", None)
            credibility = DEFAULT_CREDIBILITY if c is None else c
        elif self.credibility is not None:
            raise UsageError("--credibility is for --estimator robust")
        sensing = self.sensing or m.sensing
        if twin and sensing == "strain":
            raise UsageError(
                "--sensing strain simulates the UAV wing's strain gauges; a PRISM model's states are observed",
                hint="drop --sensing strain",
            )
        source = self._source(scenario, parameters)
        if sensing == "strain" and scenario.monitor.trials == "per_step":
            raise UsageError(
                "--sensing strain splits expected trials per panel; [monitor] trials = \"per_step\" "
                "counts one per step",
                hint=f"set trials = \"per_panel\" in {scenario.path}, or drop --sensing strain",
            )
        if sensing == "strain" and source["source"] == "stream":
            raise UsageError(
                "--sensing strain simulates the sensors; a stream reports states itself",
                hint="drop --sensing or --observations",
            )
        try:
            return MissionSettings(
                estimator=est,
                alpha=self.alpha if self.alpha is not None else v.alpha,
                epsilon=self.epsilon if self.epsilon is not None else v.epsilon,
                threshold=self.threshold if self.threshold is not None else v.threshold,
                mode=self.mode or m.mode,
                steps=self.steps if self.steps is not None else m.steps,
                precision=self.precision,
                sensing=sensing,
                planner=self.planner or DEFAULT_PLANNER,
                fast_path=DEFAULT_FAST_PATH if self.fast_path is None else self.fast_path,
                gap=DEFAULT_GAP if self.gap is None else _as_float(self.gap),
                credibility=credibility,
                pilot=self.pilot,
                pilot_seed=self.pilot_seed,
                **source,
            )
        except SettingError as e:  # an option's value: say it as the option
            raise UsageError(f"--{e.setting.replace('_', '-')} {e.message}", hint=e.hint) from None

    def _source(self, scenario: MissionSource, parameters: list[str]) -> dict:
        """Where the observations come from: a stream, or a seeded simulation at the true q."""
        seed = self.seed if self.seed is not None else scenario.monitor.seed
        if self.observations is not None:
            return {"source": "stream", "observations": self.observations, "seed": seed, "true_q": None}
        if seed is None:  # reproducible by default; the seed is printed and logged
            seed = DEFAULT_SEED
        true_q = {**scenario.true_values(), **self.true_q}
        unknown = sorted(set(true_q) - set(parameters))
        if unknown:
            raise UsageError(
                f"true value for {show_names(unknown)}, which is not a parameter of the model",
                hint=f"parameters: {', '.join(parameters)}",
            )
        missing = [p for p in parameters if p not in true_q]
        if missing:
            flags = ", ".join("--true-" + p.replace("_", "-") for p in missing)
            raise UsageError(
                f"the simulation needs the true value of {', '.join(missing)}",
                hint=f"give {flags} or `true = Q` under [parameters.NAME]",
            )
        for k, q in true_q.items():
            check_probability(q, f"true {k}")
        seed = int(seed) if isinstance(seed, int) and not isinstance(seed, bool) else seed
        return {"source": "simulation", "seed": seed, "true_q": {k: float(true_q[k]) for k in parameters}}


def _as_float(x: Any) -> Any:
    """A number as a float (an int option logs as the float it means); anything else as it is,
    for the settings to refuse."""
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else x


def settings_from_log(path: Path) -> MissionSettings:
    """The settings a log was written with (to resume without repeating the options), validated:
    a bad value is an error naming the log's line and the field."""
    header, _, _, _ = read_log(path)
    return MissionSettings.from_dict(header.get("settings"), file=str(path), line=1)


# the options a resumed mission takes from its log unless they are given again
RESUMED = (
    "estimator",
    "alpha",
    "epsilon",
    "threshold",
    "mode",
    "steps",
    "seed",
    "sensing",
    "precision",
    "planner",
    "fast_path",
    "gap",
    "credibility",
    "pilot",
    "pilot_seed",
)


def merge_resume_settings(logged: MissionSettings, opts: MonitorOptions, given: set[str]) -> MonitorOptions:
    """Options not given on the command line come from the log."""
    out = replace(opts, true_q=dict(opts.true_q))
    for k in RESUMED:
        if k not in given:
            setattr(out, k, getattr(logged, k))
    if "observations" not in given and logged.source == "stream":
        out.observations = logged.observations
    if "true_q" not in given and logged.true_q:
        out.true_q = dict(logged.true_q)
    return out


def resumed_options(log: Path, opts: MonitorOptions, given: set[str]) -> MonitorOptions:
    """The options of a mission resumed from ``log``: those not ``given`` from the log's settings.
    A log that does not exist yet, or holds only a header cut short, has none to give."""
    log = Path(log)
    if not log.exists() or not has_complete_line(log):
        return opts
    return merge_resume_settings(settings_from_log(log), opts, given)
