"""The ``NAME.props`` file twinguard writes next to a model, and the settings it carries.

Both PRISM and Storm parse the file: it holds only ``=?`` queries (PRISM rejects Storm's
``Pmax>=p [ ... ]``, and Storm rejects PRISM's ``Pmax=? [ ... ] >= p``) and one constant, the
safety threshold. The values the scenario's risk measure gives the model's parameters are written
as ``// twinguard-setting:`` comment lines (a PRISM constant of the same name would clash with the
model's own undefined constant), so ``twinguard verify NAME.prism`` can read them back and give
the scenario's verdict on the generated files. Needs no stormpy."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from twinguard.verifier.core.errors import ModelError
from twinguard.verifier.core.files import GENERATED, StrPath
from twinguard.verifier.core.options import probability_problem

from ._toml import IDENTIFIER

if TYPE_CHECKING:
    from .scenario import Scenario

SAFETY_FORMULA = '!"crash" U "goal"'
REACH_DONE = 'F "done"'
THRESHOLD_CONSTANT = "threshold"

_SETTING = re.compile(r"^// twinguard-setting: (?P<name>\S+) = (?P<value>\S+)(?:\s.*)?$")
_THRESHOLD = re.compile(rf"^const double {THRESHOLD_CONSTANT} = (?P<value>\S+);")


@dataclass(frozen=True)
class Settings:
    """What a verification of the model needs besides the model: the safety threshold and the
    value of every parameter (with how each was obtained, for the reader)."""

    threshold: float | None
    values: dict[str, float] = field(default_factory=dict)
    how: dict[str, str] = field(default_factory=dict)
    source: str | None = None  # the file they were read from


def describe(estimator: str, *, alpha: float, epsilon: float, prior: dict | None) -> str:
    """How a value was obtained, for the reader: ``cvar (alpha 0.25) of Be(2, 66)``."""
    if estimator == "fixed" or prior is None:
        return "given"
    level = {"cvar": f" (alpha {alpha:g})", "var": f" (alpha {alpha:g})", "worst": f" (epsilon {epsilon:g})"}
    return f"{estimator}{level.get(estimator, '')} of Be({prior['alpha']:g}, {prior['beta']:g})"


def scenario_settings(scenario: Scenario) -> Settings:
    """The scenario's own settings: its threshold and its risk measure of each prior (the same
    :func:`twinguard.verifier.core.risk.estimate` that ``verify`` instantiates the model with)."""
    from twinguard.verifier.core import risk  # scipy.stats: imported only when needed (the CLI starts fast)
    from twinguard.verifier.core.options import ROBUST

    v = scenario.verify
    # the robust estimator plans over a box; its point values (the file's constants) are the CVaR
    # ones, as verify and the monitor report them beside the box
    estimator = "cvar" if v.estimator == ROBUST else v.estimator
    values, how = {}, {}
    if estimator != "fixed":
        for name, p in scenario.parameters.items():
            values[name] = float(
                risk.estimate(risk.Beta(p.prior.alpha, p.prior.beta), estimator, alpha=v.alpha, epsilon=v.epsilon)
            )
            how[name] = describe(
                estimator, alpha=v.alpha, epsilon=v.epsilon, prior={"alpha": p.prior.alpha, "beta": p.prior.beta}
            )
    return Settings(threshold=v.threshold, values=values, how=how)


def settings_from_estimates(threshold: float, estimates: dict[str, dict]) -> Settings:
    """The settings a verification ran with (``estimates`` as ``verify`` reports them)."""
    return Settings(
        threshold=threshold,
        values={k: e["value"] for k, e in estimates.items()},
        how={
            k: describe(e["estimator"], alpha=e["alpha"], epsilon=e["epsilon"], prior=e["posterior"])
            for k, e in estimates.items()
        },
    )


def render_properties(scenario: Scenario, settings: Settings | None = None) -> str:
    """The properties file of a scenario (one property per line), marked as twinguard's by its
    first line like the models. ``settings`` default to the scenario's own."""
    s = settings or scenario_settings(scenario)
    name = scenario.name
    values = [f"{k}={v!r}" for k, v in s.values.items()] + [f"{k}={v}" for k, v in scenario.cost_constants().items()]
    consts = ",".join(values)
    lines = [
        f'// twinguard: properties of scenario "{name}"',
        "// PRISM and Storm both read this file; the model's parameters and costs are undefined constants:",
        f"//   prism {name}.prism {name}.props -const {consts or 'NAME=VALUE'}",
        f"//   storm --prism {name}.prism --prop {name}.props --constants {consts or 'NAME=VALUE'}",
        f"// `twinguard verify {name}.prism` reads the settings below (its options override them).",
    ]
    for k, v in s.values.items():
        lines.append(f"// twinguard-setting: {k} = {v!r}  ({s.how.get(k, 'given')})")
    lines += [
        "// the safety threshold p: some scheduler reaches the goal without crashing with probability",
        "// >= p iff max_safety >= p (PRISM: Pmax=? [ ... ] >= threshold; Storm: Pmax>=p [ ... ]).",
        "// twinguard's verdict is about the scheduler it reports, whose own safety it checks.",
        f"const double {THRESHOLD_CONSTANT} = {s.threshold!r};",
        "",
        "// best achievable safety: reach the goal without crashing",
        f'"max_safety": Pmax=? [ {SAFETY_FORMULA} ];',
        "// minimum expected total cost (failure cost included) until goal or crash",
        f'"min_cost": R{{"cost"}}min=? [ {REACH_DONE} ];',
        "",
    ]
    return "\n".join(lines)


def read_settings(path: StrPath) -> Settings | None:
    """The settings of a properties file twinguard wrote (None for any other file, or none at
    all). A twinguard file whose settings do not parse is an input error naming the line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    lines = text.splitlines()
    if not lines or not lines[0].startswith(GENERATED):
        return None
    threshold, values, how = None, {}, {}
    seen: dict[str | None, int] = {}  # a setting's name (None: the threshold) -> the line that set it
    for number, line in enumerate(lines, start=1):
        m = _SETTING.match(line) or _THRESHOLD.match(line)
        if not m:
            continue
        _once(seen, m.groupdict().get("name"), number, path)
        try:
            value = float(m.group("value"))
        except ValueError:
            value = math.nan
        problem = probability_problem(value)
        if problem:
            raise ModelError(
                f"setting {m.group('value')!r}: {problem}",
                file=str(path),
                line=number,
                hint="regenerate the file with `twinguard generate`",
            )
        if "name" in m.groupdict():
            key = m.group("name")
            if not IDENTIFIER.match(key):
                raise ModelError(f"setting name {key!r} is not a PRISM identifier", file=str(path), line=number)
            values[key] = value
            how[key] = f"from {path.name}"
        else:
            threshold = value
    if threshold is None and not values:
        return None
    return Settings(threshold=threshold, values=values, how=how, source=str(path))


def _once(seen: dict[str | None, int], key: str | None, number: int, path: Path) -> None:
    """A setting is given on one line: a second line for it (whatever its value) is refused, naming
    both, rather than one of the two silently winning."""
    if key in seen:
        what = "the threshold" if key is None else key
        raise ModelError(
            f"{what} is set twice, on lines {seen[key]} and {number}",
            file=str(path),
            line=number,
            hint="keep one of the two lines, or regenerate the file with `twinguard generate`",
        )
    seen[key] = number
