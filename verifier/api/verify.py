"""``twinguard.verify``: one verification of a scenario or a PRISM MDP, as a typed result that
needs no folder (:class:`~.results.VerifyResult`; it writes ``twinguard verify``'s files on
request). The command line calls :func:`run_verification` with its own options, in a child
process under its limits."""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from twinguard.generator import Scenario, load_scenario
from twinguard.verifier import storm
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.options import (
    BYTES_PER_STATE,
    DEFAULT_MAX_STATES,
    DEFAULT_METHOD,
    DEFAULT_MODE,
    DEFAULT_PRECISION,
    ESTIMATORS,
    PRISM_SUFFIXES,
    check_method,
)
from twinguard.verifier.core.risk import Beta
from twinguard.verifier.planning import Spec, Verification, VerifyOptions, verify_prism, verify_scenario

from .results import VerifyResult

Target = Scenario | str | os.PathLike[str]
Runner = Callable[..., Verification]  # runner(fn, *args) -> fn(*args), wherever it runs


def target_of(target: Target) -> Scenario | Path:
    """A loaded scenario, or the path of a PRISM file (a ``.prism``, ``.nm`` or ``.pm`` name); a
    bundled scenario's name or a scenario file is loaded."""
    if isinstance(target, Scenario):
        return target
    if not isinstance(target, (str, os.PathLike)):
        raise UsageError(
            f"cannot verify a {type(target).__name__}",
            hint="give a Scenario, a scenario's name or file, or a PRISM file",
        )
    path = Path(target)
    if path.suffix in PRISM_SUFFIXES:
        if not path.is_file():
            raise UsageError("no such PRISM file", hint=f"verify {target}")
        return path
    return load_scenario(str(target))


def run_verification(target: Scenario | Path, opts: VerifyOptions, *, runner: Runner | None = None) -> VerifyResult:
    """Verify ``target`` with ``opts``; ``runner(fn, *args)`` runs the work (default: here; the
    command line: in a child process under its time and memory limits). A scenario's model is
    rendered into a temporary folder that this process owns and removes, whatever the work does."""
    run = runner or (lambda fn, *args: fn(*args))
    if isinstance(target, Scenario):
        with tempfile.TemporaryDirectory(prefix="twinguard-verify-") as scratch:
            return VerifyResult.of(run(verify_scenario, target, opts, Path(scratch)))
    return VerifyResult.of(run(verify_prism, Path(target), opts))


def probabilities(what: str, values: Mapping[str, float] | None) -> dict[str, float]:
    out = {}
    for k, q in (values or {}).items():
        if isinstance(q, bool) or not isinstance(q, (int, float)) or not 0.0 <= q <= 1.0:
            raise UsageError(f"{what} {k}={q!r}: a damage probability must lie in [0, 1]")
        out[str(k)] = float(q)
    return out


def _positive(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def _betas(posteriors: Mapping[str, tuple[float, float] | Beta] | None) -> dict[str, Beta]:
    out = {}
    for k, d in (posteriors or {}).items():
        a, b = (d.a, d.b) if isinstance(d, Beta) else tuple(d)
        if not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0 for x in (a, b)
        ):
            raise UsageError(f"posteriors {k}={d!r}: Beta parameters must be finite and > 0")
        out[str(k)] = Beta(float(a), float(b))
    return out


def verify(
    target: Target,
    *,
    estimator: str | None = None,
    alpha: float | None = None,
    epsilon: float | None = None,
    credibility: float | None = None,
    threshold: float | None = None,
    mode: str = DEFAULT_MODE,
    values: Mapping[str, float] | None = None,
    posteriors: Mapping[str, tuple[float, float] | Beta] | None = None,
    from_state: Mapping[str, int] | None = None,
    constants: Mapping[str, Any] | None = None,
    properties: Sequence[str] = (),
    goal_label: str | None = None,
    crash_label: str | None = None,
    done_label: str | None = None,
    reward: str | None = None,
    precision: float = DEFAULT_PRECISION,
    method: str = DEFAULT_METHOD,
    exact: bool = False,
    max_states: int = DEFAULT_MAX_STATES,
    progress: Callable[[str], None] | None = None,
    time_limit: float | None = None,
) -> VerifyResult:
    """Verify ``target`` -- a :class:`~twinguard.generator.Scenario`, a bundled scenario's name, a
    scenario file or a PRISM MDP file -- as ``twinguard verify`` does, and return the result.

    The options are the command's (``twinguard verify --help``): ``estimator`` (a risk measure,
    ``fixed`` or ``robust``; default: the scenario's), ``alpha``, ``epsilon``, ``credibility``,
    ``threshold``, ``mode`` (``penalty`` or ``constrained``), ``values`` (parameter -> value,
    ``--param``), ``posteriors`` (parameter -> Beta ``(a, b)``, ``--posterior``), ``from_state``
    (variable -> value), ``constants`` and ``properties`` (a PRISM file's), the labels and reward
    that define safety and cost (``goal``, ``crash``, ``done``, ``cost`` unless named), the
    ``precision`` of Storm's sound value iteration, its sound solution ``method`` (one of
    :data:`~twinguard.verifier.core.options.METHODS`; unsound ones are refused), ``exact`` (``--exact``:
    rational arithmetic, the report's values with their fractions) and the ``max_states`` refused beyond.
    ``progress`` is told each stage. Without ``time_limit`` Storm runs in this process; with it
    (seconds), in a forked child process under that time and a memory budget of ``max_states`` x
    :data:`~twinguard.verifier.core.options.BYTES_PER_STATE` bytes, as the command runs it: a file
    that crashes Storm (a signal) or outgrows the limits raises a
    :class:`~twinguard.verifier.core.errors.ModelError` or ``LimitError`` naming it instead of
    ending the caller's process (``progress`` is then called in the child). Nothing is written
    (the scenario's model is parsed from a temporary file): :meth:`VerifyResult.write` writes the
    files. Bad input raises a :class:`~twinguard.verifier.core.errors.TwinguardError` naming it."""
    if estimator is not None and estimator not in ESTIMATORS:
        raise UsageError(f"unknown estimator {estimator!r}", hint=f"use one of {', '.join(ESTIMATORS)}")
    if time_limit is not None and not _positive(time_limit):
        raise UsageError(f"time_limit={time_limit!r}: a time limit is a finite number of seconds > 0")
    labels = {"goal": goal_label, "crash": crash_label, "done": done_label, "reward": reward}
    named = {k: v for k, v in labels.items() if v is not None}
    opts = VerifyOptions(
        estimator=estimator,
        alpha=alpha,
        epsilon=epsilon,
        threshold=threshold,
        fixed=probabilities("values", values),
        precision=precision,
        method=check_method(method),
        exact=bool(exact),
        spec=Spec(**named),
        properties=tuple(properties),
        constants={str(k): str(v) for k, v in (constants or {}).items()},
        spec_given=any(k in named for k in ("goal", "crash", "reward")),
        progress=progress,
        mode=mode,
        posteriors=_betas(posteriors),
        state=dict(from_state) if from_state else None,
        max_states=max_states,
        credibility=credibility,
    )
    subject = target_of(target)
    if time_limit is None:
        return run_verification(subject, opts)
    name = subject.name if isinstance(subject, Scenario) else str(subject)
    source = str(subject.path) if isinstance(subject, Scenario) else str(subject)

    def isolated(fn: Callable[..., Verification], *args: Any) -> Verification:
        return storm.run_isolated(
            fn,
            *args,
            what=f"verifying {name}",
            file=source,
            seconds=float(time_limit),
            memory=max_states * BYTES_PER_STATE,
            memory_hint=f"the model grew past about max_states={max_states:,} states "
            f"({BYTES_PER_STATE} bytes a state); raise max_states to build it",
        )

    return run_verification(subject, opts, runner=isolated)
