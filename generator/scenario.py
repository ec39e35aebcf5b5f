"""Scenario files (TOML): where they are found, the :class:`Scenario` they load into, and loading.

A scenario fixes every structural value of a model (the grid, the damage levels, the costs) and
carries the Beta priors of the parameters and the verification settings. Every field is validated
(the sections one by one in :mod:`twinguard.generator._sections`, into the records of
:mod:`twinguard.generator._fields`; the model's own sections by the validator its module registers
here), and every error names the file, the line and the field.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

from twinguard.verifier.core import contract
from twinguard.verifier.core.errors import LimitError, ScenarioError, show_name

from ._fields import (
    Damage,
    DamageLaw,
    Manoeuvre,
    MonitorSettings,
    Parameter,
    VerifySettings,
    _num,
    invariant_law,
    used_parameters,
    wing_terms,
)
from ._sections import (
    MAX_COST,
    _load_damage,
    _load_manoeuvres,
    _load_monitor,
    _load_parameters,
    _load_sensors,
    _load_verify,
    prior_from_mode,
)
from ._toml import Doc

__all__ = [
    "Scenario",
    "load_scenario",
    "parse_scenario",
    "register_model",
    "resolve_scenario_path",
    "models_dir",
    "bundled_scenarios",
    "prior_from_mode",
    "Damage",
    "DamageLaw",
    "Manoeuvre",
    "Parameter",
    "MonitorSettings",
    "VerifySettings",
    "used_parameters",
    "wing_terms",
    "invariant_law",
]

SCENARIO_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
DEFAULT_SCENARIO = "uav_delivery"


def models_dir() -> Path:
    """The folder holding the bundled templates and scenarios: the package :mod:`twinguard.models`
    (package data in a wheel, the repository's ``models/`` in a checkout), found from any working
    directory."""
    return Path(str(resources.files("twinguard.models")))


def resolve_scenario_path(name_or_path: str | None) -> Path:
    """The scenario file a SCENARIO argument names. A bundled name (``uav_delivery``) wins over a
    file or folder of that name in the working directory; an argument that looks like a path (it
    holds a ``/`` or ends in ``.toml``: ``./x.toml``, ``x.toml``) is that file, and a bare
    ``x.toml`` that is not there falls back to the bundled ``x``. ``None``: the default scenario."""
    if name_or_path is None:
        name_or_path = DEFAULT_SCENARIO
    arg = str(name_or_path)
    looks_like_path = os.sep in arg or "/" in arg or arg.endswith(".toml")
    if not looks_like_path and arg in bundled_scenarios():
        return models_dir() / f"{arg}.toml"
    p = Path(arg)
    if p.is_dir():
        raise ScenarioError(
            "this is a folder, not a scenario file",
            file=arg,
            hint=f"give a .toml file or a bundled name ({', '.join(bundled_scenarios())})",
        )
    if p.exists():
        return p
    bundled = models_dir() / (p.name if p.suffix == ".toml" else p.name + ".toml")
    if p.parent == Path(".") and bundled.exists():
        return bundled
    raise ScenarioError(
        "no such scenario file",
        file=arg,
        hint=f"give a path to a .toml file or one of: {', '.join(bundled_scenarios())}",
    )


def bundled_scenarios() -> list[str]:
    """The scenario files of models/ (a twin file there, such as rover.toml, is a PRISM model's)."""
    return sorted(p.stem for p in models_dir().glob("*.toml") if not _is_twin_file(p))


def _is_twin_file(path: Path) -> bool:
    """Does the file open a [twin] table (a twin file, twinguard.generator.twin), not a scenario?"""
    for line in path.read_text(encoding="utf-8").splitlines():
        text = line.split("#", 1)[0].strip()
        if text.startswith("["):
            return text == "[twin]"
    return False


@dataclass(frozen=True)
class Scenario:
    name: str
    model: str
    path: str
    description: str
    damage: Damage
    manoeuvres: tuple[Manoeuvre, ...]
    failure_cost: float
    parameters: dict[str, Parameter]
    verify: VerifySettings
    spec: dict[str, Any] = field(default_factory=dict)  # model-specific, validated
    monitor: MonitorSettings = field(default_factory=MonitorSettings)
    sensors: dict[str, Any] = field(default_factory=dict)  # [sensors]: the strain-sensor model's fields
    sensors_lines: dict[str, int | None] = field(default_factory=dict, compare=False)
    laws: dict[str, DamageLaw] = field(default_factory=dict)  # manoeuvre class -> its damage law

    def law(self, name: str) -> DamageLaw:
        """The damage law of the class manoeuvres call ``name`` (state-invariant unless declared)."""
        if name in self.laws:
            return self.laws[name]
        return invariant_law(name, self.damage.failure_level)

    @property
    def state_dependent(self) -> bool:
        return any(law.state_dependent for law in self.laws.values())

    def truth_scenario(self) -> Scenario | None:
        """The simulated asset's own model when it differs from the planner's: every parameter with
        ``true_bands`` becomes banded (NAME_b0, ... with the band's true value); None otherwise."""
        mismatched = {n: p for n, p in self.parameters.items() if p.true_bands}
        if not mismatched:
            return None
        params, laws = {}, dict(self.laws)
        for n, p in self.parameters.items():
            if not p.true_bands:  # not mismatched
                params[n] = p
                continue
            per_level: list[str] = []
            for i, (lo, hi, q) in enumerate(p.true_bands):
                params[f"{n}_b{i}"] = Parameter(f"{n}_b{i}", p.prior, q, family=n, band=(lo, hi))
                per_level += [f"{n}_b{i}"] * (hi - lo + 1)
            laws[n] = DamageLaw(n, "bands", tuple(per_level), (1.0,) * self.damage.failure_level)
        spec = dict(self.spec)
        ctx = dict(spec.get("context", {}))
        ctx["parameters_used"] = used_parameters(laws, self.flown_manoeuvres(), self.damage)
        if "flown" in ctx:
            ctx["flown"] = [
                {
                    **f,
                    **wing_terms(
                        laws.get(f["parameter"]) or invariant_law(f["parameter"], self.damage.failure_level),
                        self.damage,
                    ),
                }
                for f in ctx["flown"]
            ]
        spec["context"] = ctx
        return replace(self, name=f"{self.name}_truth", parameters=params, laws=laws, spec=spec)

    def true_values(self) -> dict[str, float]:
        """The simulated asset's damage probabilities (``true`` of each parameter that has one)."""
        return {n: p.true_value for n, p in self.parameters.items() if p.true_value is not None}

    def flown_manoeuvres(self) -> tuple[Manoeuvre, ...]:
        """The manoeuvres the model flies (collision avoidance drops the aggressive ones when
        ``allow_aggressive = false``)."""
        flown = self.spec.get("context", {}).get("flown")
        if flown is None:
            return self.manoeuvres
        names = {m["name"] for m in flown}
        return tuple(m for m in self.manoeuvres if m.name in names)

    def actions(self) -> dict[str, dict]:
        """Every decision action of the rendered model -> its manoeuvre, parameter and effect
        (twinguard.verifier.core.contract.action_table): the exact map from observed actions to manoeuvres."""
        return contract.action_table(self.model, [(m.name, m.parameter, m.move) for m in self.flown_manoeuvres()])

    @property
    def estimated_states(self) -> int:
        """An upper bound of the model's reachable states, from the grid (or bands and time), the
        damage levels and the manoeuvres: known before anything is rendered or built."""
        return int(self.spec["estimated_states"])

    def check_size(self, max_states: int) -> None:
        """Refuse a scenario whose model may exceed ``max_states`` states, before any work."""
        if self.estimated_states > max_states:
            raise LimitError(
                f"scenario {self.name!r} may have up to {self.estimated_states:,} states, more than "
                f"--max-states {max_states:,}",
                file=self.path,
                hint="a smaller grid, fewer damage levels or a shorter encounter; or raise --max-states",
            )

    def report_context(self) -> dict:
        """The plain-data part of the scenario that reports and figures need (grid, targets, bands,
        manoeuvres and each action's effect); stored in report.json and the mission log's header."""
        ctx = self.spec.get("context", {})
        keep = ("width", "height", "start", "targets", "no_fly", "bands", "own_initial", "intruder_initial", "horizon")
        return {
            "model": self.model,
            "name": self.name,
            "context": {k: ctx[k] for k in keep if k in ctx},
            "damage": {"initial": list(self.damage.initial), "failure_level": self.damage.failure_level},
            "manoeuvres": [{"name": m.name, "parameter": m.parameter, "cost": m.cost} for m in self.manoeuvres],
            "actions": self.actions(),
            **self._laws_context(),
        }

    def _laws_context(self) -> dict:
        """The state-dependent damage laws (none for the paper's model): per class its form, the
        levels of each band's parameter, the growth factors and cap."""
        if not self.laws:
            return {}
        out = {}
        for name, law in self.laws.items():
            levels = {p: [z for z, q in enumerate(law.parameters) if q == p] for p in law.names}
            out[name] = {
                "form": law.form,
                "bands": {p: [zs[0], zs[-1]] for p, zs in levels.items()},
                "factors": list(law.factors),
                "cap": law.cap,
            }
        return {"damage_laws": out}

    def cost_constants(self) -> dict[str, str]:
        """The model's cost constants and the scenario's values, as the files write them: one
        ``cost_NAME`` per manoeuvre flown and ``failure_cost``. The model declares them undefined with
        these values as twinguard's defaults (so PRISM's ``-const`` can sweep them); the properties
        file's command lines give them to PRISM and Storm."""
        costs = {f"cost_{m.name}": str(_num(m.cost)) for m in self.flown_manoeuvres()}
        costs["failure_cost"] = str(_num(self.failure_cost))
        return costs

    @property
    def template(self) -> str:
        return f"{self.model}.prism.j2"

    def context(self) -> dict[str, Any]:
        """Everything a template may use; plain data only."""
        ctx: dict[str, Any] = {
            "name": self.name,
            "damage": {"initial": list(self.damage.initial), "failure_level": self.damage.failure_level},
            "manoeuvres": [
                {
                    "name": m.name,
                    "parameter": m.parameter,
                    "cost": _num(m.cost),
                    "move": m.move,
                    **wing_terms(self.law(m.parameter), self.damage),
                }
                for m in self.manoeuvres
            ],
            "failure_cost": _num(self.failure_cost),
            "parameters": list(self.parameters),
        }
        ctx.update(self.spec.get("context", {}))
        ctx["costs"] = self.cost_constants()
        return ctx


KNOWN_SECTIONS = {"scenario", "damage", "manoeuvres", "failure", "parameters", "verify", "monitor", "sensors"}
# Model-specific validators: model name -> (extra sections, default manoeuvres,
# function(doc, scenario fields) -> spec). The model modules register themselves on import.
MODEL_VALIDATORS: dict[str, tuple[set[str], tuple[Manoeuvre, ...], Callable[[Doc, dict], dict]]] = {}


def register_model(name: str, sections: set[str], default_manoeuvres: tuple[Manoeuvre, ...] = ()):
    def deco(fn):
        MODEL_VALIDATORS[name] = (sections, default_manoeuvres, fn)
        return fn

    return deco


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Load and validate a scenario; ``None`` or a bare name loads a bundled one."""
    p = resolve_scenario_path(None if path is None else str(path))
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"cannot read the scenario: {e}", file=str(p)) from None
    return parse_scenario(text, str(p))


def parse_scenario(text: str, path: str = "<scenario>") -> Scenario:
    doc = Doc(path, text)
    doc.table("scenario")
    doc.check_keys("scenario", {"name", "model", "description"})
    name = doc.string("scenario.name", pattern=SCENARIO_NAME)
    model = doc.string("scenario.model")
    if model not in MODEL_VALIDATORS:
        raise doc.error(
            "scenario.model", f"unknown model {model!r}", hint=f"known models: {', '.join(sorted(MODEL_VALIDATORS))}"
        )
    description = doc.string("scenario.description", "")
    extra_sections, default_manoeuvres, validate = MODEL_VALIDATORS[model]
    unknown = set(doc.data) - KNOWN_SECTIONS - extra_sections
    if unknown:
        s = sorted(unknown)[0]
        raise doc.error(
            s,
            f"unknown section [{show_name(s)}]",
            hint=f"sections are: {', '.join(sorted(KNOWN_SECTIONS | extra_sections))}",
        )
    damage = _load_damage(doc)  # first: a banded or growing parameter is defined over its levels
    params, laws = _load_parameters(doc, damage.failure_level)
    classes = {n: p for n, p in params.items() if p.family is None} | laws
    manoeuvres = _load_manoeuvres(doc, classes, default_manoeuvres)
    failure_cost = 0.0
    if "failure" in doc.data:
        doc.table("failure")
        doc.check_keys("failure", {"cost"})
        failure_cost = doc.number("failure.cost", lo=0.0, hi=MAX_COST)
    verify = _load_verify(doc)
    monitor = _load_monitor(doc)
    if monitor.trials == "per_step" and any(law.state_dependent for law in laws.values()):
        raise doc.error(
            "monitor.trials",
            "per_step counts one trial per step, which no band or level owns",
            hint="state-dependent damage needs trials = \"per_panel\"",
        )
    sensors, sensors_lines = _load_sensors(doc)
    fields = {"damage": damage, "manoeuvres": manoeuvres, "parameters": params, "laws": laws}
    spec = validate(doc, fields)
    scenario = Scenario(
        name=name,
        model=model,
        path=path,
        description=description,
        damage=damage,
        manoeuvres=manoeuvres,
        failure_cost=failure_cost,
        parameters=params,
        verify=verify,
        spec=spec,
        monitor=monitor,
        sensors=sensors,
        sensors_lines=sensors_lines,
        laws=laws,
    )
    try:
        scenario.actions()
    except ValueError as e:  # two manoeuvres whose actions share a name: observations would be ambiguous
        raise doc.error("manoeuvres", str(e), hint="rename one of the manoeuvres") from None
    return scenario
