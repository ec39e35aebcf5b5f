"""What a mission is flown with: the command line's options resolved against the scenario (and, on
resume, the log's own settings)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from twinguard.generator import Scenario
from twinguard.verifier.core.errors import UsageError, show_names
from twinguard.verifier.core.missionlog import read_log
from twinguard.verifier.core.options import (
    DEFAULT_CREDIBILITY,
    DEFAULT_GAP,
    DEFAULT_PRECISION,
    DEFAULT_SEED,
    MODES,
    PLANNERS,
    RISK_MEASURES,
    ROBUST,
    check_credibility,
    check_probability,
)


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

    def resolve(self, scenario: Scenario, parameters: list[str]) -> dict:
        """The effective settings (plain data, stored in the log's header)."""
        v, m = scenario.verify, scenario.monitor
        est = self.estimator or v.estimator
        if est not in RISK_MEASURES + (ROBUST,):
            raise UsageError(
                f"the monitor estimates q from its posterior; estimator {est!r} cannot",
                hint=f"use one of {', '.join(RISK_MEASURES + (ROBUST,))}",
            )
        missing = [p for p in parameters if p not in scenario.parameters]
        if missing:
            raise UsageError(
                f"parameter(s) {', '.join(missing)} have no prior in {scenario.path}",
                hint="give each [parameters.NAME] a prior",
            )
        out: dict[str, Any] = {
            "estimator": est,
            "alpha": self.alpha if self.alpha is not None else v.alpha,
            "epsilon": self.epsilon if self.epsilon is not None else v.epsilon,
            "threshold": self.threshold if self.threshold is not None else v.threshold,
            "mode": self.mode or m.mode,
            "steps": self.steps if self.steps is not None else m.steps,
            "precision": self.precision,
            "sensing": self.sensing or m.sensing,
            "planner": self.planner or "engine",
            "fast_path": True if self.fast_path is None else bool(self.fast_path),
            "gap": DEFAULT_GAP if self.gap is None else float(self.gap),
        }
        if est == ROBUST:  # plans over the credible box; the logged point estimates are CVaR's
            c = self.credibility if self.credibility is not None else getattr(v, "credibility", None)
            out["credibility"] = check_credibility(DEFAULT_CREDIBILITY if c is None else c)
        elif self.credibility is not None:
            raise UsageError("--credibility is for --estimator robust")
        if out["planner"] not in PLANNERS:
            raise UsageError(f"unknown planner {out['planner']!r}", hint=f"use {' or '.join(PLANNERS)}")
        if not 0.0 <= out["gap"] <= 1.0:
            raise UsageError(f"--gap must lie in [0, 1] (a relative gap), got {out['gap']}")
        if out["mode"] not in MODES:
            raise UsageError(f"unknown mode {out['mode']!r}", hint=f"use {' or '.join(MODES)}")
        if not isinstance(out["steps"], int) or out["steps"] < 1:
            raise UsageError(f"--steps must be a positive integer, got {out['steps']!r}")
        out.update(self._source(scenario, parameters))
        if out["sensing"] == "strain" and scenario.monitor.trials == "per_step":
            raise UsageError(
                "--sensing strain splits expected trials per panel; [monitor] trials = \"per_step\" "
                "counts one per step",
                hint=f"set trials = \"per_panel\" in {scenario.path}, or drop --sensing strain",
            )
        if out["sensing"] == "strain" and out["source"] == "stream":
            raise UsageError(
                "--sensing strain simulates the sensors; a stream reports states itself",
                hint="drop --sensing or --observations",
            )
        return out

    def _source(self, scenario: Scenario, parameters: list[str]) -> dict:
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
        return {"source": "simulation", "seed": int(seed), "true_q": {k: float(true_q[k]) for k in parameters}}


def settings_from_log(path: Path) -> dict:
    """The settings a log was written with (to resume without repeating the options)."""
    header, _, _, _ = read_log(path)
    return header["settings"]


def merge_resume_settings(logged: dict, opts: MonitorOptions, given: set[str]) -> MonitorOptions:
    """Options not given on the command line come from the log."""
    out = MonitorOptions(**{**opts.__dict__})
    for k in (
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
    ):
        if k not in given and k in logged:
            setattr(out, k, logged[k])
    if "observations" not in given and logged.get("source") == "stream":
        out.observations = logged.get("observations")
    if "true_q" not in given and logged.get("true_q"):
        out.true_q = dict(logged["true_q"])
    return out
