"""The options of a verification (:class:`VerifyOptions`) and what is checked of them before any
work: the threshold, the settings a generated ``.props`` file gives, where ``--method`` applies and
what a scenario cannot take."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from twinguard.generator import Scenario, read_settings
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.options import (
    DEFAULT_MAX_STATES,
    DEFAULT_METHOD,
    DEFAULT_MODE,
    DEFAULT_PRECISION,
    DEFAULT_THRESHOLD,
    ROBUST,
    check_method,
)

from .spec import Spec


@dataclass
class VerifyOptions:
    estimator: str | None = None  # None: the scenario's
    alpha: float | None = None
    epsilon: float | None = None
    threshold: float | None = None
    fixed: dict[str, float] = field(default_factory=dict)  # parameter -> value (overrides estimator)
    precision: float = DEFAULT_PRECISION
    method: str = DEFAULT_METHOD  # Storm's sound solution method (options.METHODS)
    spec: Spec = field(default_factory=Spec)
    properties: tuple[str, ...] = ()
    constants: dict[str, str] = field(default_factory=dict)
    spec_given: bool = False  # the user named labels/reward explicitly: they must exist
    progress: object = None  # callable(str) told of each stage (the CLI prints it on stderr)
    mode: str = DEFAULT_MODE  # penalty: min expected cost; constrained: min cost s.t. safety >= p
    posteriors: dict = field(default_factory=dict)  # parameter -> risk.Beta replacing the prior
    state: dict | None = None  # verify from this state (variable -> value) instead of the initial one
    max_states: int = DEFAULT_MAX_STATES
    credibility: float | None = None  # robust estimator: the credible box's mass (None: the scenario's)
    explain: bool = True  # write explanation.json: crash paths, critical states, a witness (explain.py)
    exact: bool = False  # rational arithmetic end to end (penalty mode: planning.exact)

    def say(self, stage: str) -> None:
        if callable(self.progress):
            self.progress(stage)


def threshold_of(opts: VerifyOptions, scenario: Scenario | None) -> float:
    """--threshold, else the scenario's (or the generated .props file's), else the default."""
    threshold = (
        opts.threshold if opts.threshold is not None else (scenario.verify.threshold if scenario else DEFAULT_THRESHOLD)
    )
    if not 0.0 <= threshold <= 1.0:
        raise UsageError(f"--threshold must be a probability in [0, 1], got {threshold}")
    return threshold


def with_settings_of(prism: Path, parameters: list[str], opts: VerifyOptions) -> tuple[VerifyOptions, dict | None]:
    """A PRISM file twinguard generated has its scenario's settings in the ``.props`` beside it:
    the threshold (unless --threshold is given) and the parameters' values (unless the user chose
    an estimator, or gave the parameter a value or a posterior), so that verifying the generated
    files gives the scenario's verdict. Returns the options and what was taken from where."""
    path = Path(prism).with_suffix(".props")
    settings = read_settings(path) if path.is_file() else None
    if settings is None:
        return opts, None
    taken, threshold, fixed = [], opts.threshold, dict(opts.fixed)
    if threshold is None and settings.threshold is not None:
        threshold = settings.threshold
        taken.append("threshold")
    if opts.estimator in (None, "fixed"):
        for name, value in settings.values.items():
            if name in parameters and name not in fixed and name not in opts.posteriors:
                fixed[name] = value
                taken.append(name)
    if not taken:
        return opts, None
    opts.say(f"settings from {path.name}: {', '.join(taken)}")
    return replace(opts, threshold=threshold, fixed=fixed), {"file": str(path), "taken": taken}


def check_method_scope(opts: VerifyOptions, scenario: Scenario | None) -> None:
    """``--method`` is one of Storm's sound methods, and applies to the checks it governs: the
    constrained mode's multi-objective query and LP, and the robust estimator's robust value
    iteration, have solvers of their own that it would not reach."""
    check_method(opts.method)
    if opts.method == DEFAULT_METHOD:
        return
    robust = (opts.estimator or (scenario.verify.estimator if scenario else None)) == ROBUST
    if opts.mode == "constrained" or robust:
        what = (
            "--mode constrained (multi-objective query and LP)"
            if opts.mode == "constrained"
            else "--estimator robust (robust value iteration)"
        )
        raise UsageError(
            f"--method {opts.method} sets Storm's solver for penalty-mode checks; {what} has solvers of its own",
            hint=f"leave --method at {DEFAULT_METHOD} with {what.split(' (')[0]}",
        )


def check_scenario_options(opts: VerifyOptions) -> None:
    """What a scenario cannot take (before any work)."""
    if opts.constants:
        raise UsageError("--const is for PRISM files; a scenario fixes its constants itself")
