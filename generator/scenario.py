"""Scenario files (TOML): loading and validation.

A scenario fixes every structural value of a model (the grid, the damage levels, the costs) and
carries the Beta priors of the parameters and the verification settings. Every field is validated
here, and every error names the file, the line and the field.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from verifier.core import contract
from verifier.core.errors import LimitError, ScenarioError
from verifier.core.options import ESTIMATORS, MODES, SENSING

from ._toml import Doc

SCENARIO_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
DEFAULT_SCENARIO = "uav_delivery"


def models_dir() -> Path:
    """The folder holding the bundled templates and scenarios.

    ``models/`` sits beside this package both in a checkout and in an installed wheel (it ships as
    package data), so it is found from any working directory.
    """
    return Path(__file__).resolve().parent.parent / "models"


def resolve_scenario_path(name_or_path: str | None) -> Path:
    """A path to a scenario file; a bare name (``uav_delivery``) finds the bundled scenario."""
    if name_or_path is None:
        name_or_path = DEFAULT_SCENARIO
    p = Path(name_or_path)
    if p.exists():
        return p
    bundled = models_dir() / (p.name if p.suffix == ".toml" else p.name + ".toml")
    if p.parent == Path(".") and bundled.exists():
        return bundled
    raise ScenarioError("no such scenario file", file=str(name_or_path),
                        hint=f"give a path to a .toml file or one of: {', '.join(bundled_scenarios())}")


def bundled_scenarios() -> list[str]:
    return sorted(p.stem for p in models_dir().glob("*.toml"))


# ---------------------------------------------------------------------------------------------
# Dataclasses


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


@dataclass(frozen=True)
class Manoeuvre:
    name: str
    parameter: str
    cost: float
    move: int = 1          # model-specific step size (the collision model uses it)


@dataclass(frozen=True)
class Damage:
    initial: tuple[int, int]
    failure_level: int


@dataclass(frozen=True)
class VerifySettings:
    estimator: str = "cvar"
    alpha: float = 0.25
    epsilon: float = 0.01
    threshold: float = 0.99


@dataclass(frozen=True)
class MonitorSettings:
    """[monitor]: how ``twinguard monitor`` flies the mission by default."""

    steps: int = 200                 # at most this many manoeuvres
    seed: int | None = None          # simulation seed (the command line's --seed wins)
    mode: str = "penalty"
    sensing: str = "exact"           # exact: the damage state is observed; strain: estimated from sensors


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
    spec: dict[str, Any] = field(default_factory=dict)   # model-specific, validated
    monitor: MonitorSettings = field(default_factory=MonitorSettings)
    sensors: dict[str, Any] = field(default_factory=dict)   # [sensors]: the strain-sensor model's fields
    sensors_lines: dict[str, int | None] = field(default_factory=dict, compare=False)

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
        (verifier.core.contract.action_table): the exact map from observed actions to manoeuvres."""
        return contract.action_table(self.model, [(m.name, m.parameter, m.move) for m in self.flown_manoeuvres()])

    @property
    def estimated_states(self) -> int:
        """An upper bound of the model's reachable states, from the grid (or bands and time), the
        damage levels and the manoeuvres: known before anything is rendered or built."""
        return int(self.spec["estimated_states"])

    def check_size(self, max_states: int) -> None:
        """Refuse a scenario whose model may exceed ``max_states`` states, before any work."""
        if self.estimated_states > max_states:
            raise LimitError(f"scenario {self.name!r} may have up to {self.estimated_states:,} states, more than "
                             f"--max-states {max_states:,}", file=self.path,
                             hint="a smaller grid, fewer damage levels or a shorter encounter; or raise --max-states")

    def report_context(self) -> dict:
        """The plain-data part of the scenario that reports and figures need (grid, targets, bands,
        manoeuvres and each action's effect); stored in report.json and the mission log's header."""
        ctx = self.spec.get("context", {})
        keep = ("width", "height", "start", "targets", "no_fly", "bands", "own_initial", "intruder_initial", "horizon")
        return {"model": self.model, "name": self.name, "context": {k: ctx[k] for k in keep if k in ctx},
                "damage": {"initial": list(self.damage.initial), "failure_level": self.damage.failure_level},
                "manoeuvres": [{"name": m.name, "parameter": m.parameter, "cost": m.cost} for m in self.manoeuvres],
                "actions": self.actions()}

    @property
    def template(self) -> str:
        return f"{self.model}.prism.j2"

    def context(self) -> dict[str, Any]:
        """Everything a template may use; plain data only."""
        ctx = {
            "name": self.name,
            "damage": {"initial": list(self.damage.initial), "failure_level": self.damage.failure_level},
            "manoeuvres": [{"name": m.name, "parameter": m.parameter, "cost": _num(m.cost), "move": m.move}
                           for m in self.manoeuvres],
            "failure_cost": _num(self.failure_cost),
            "parameters": list(self.parameters),
        }
        ctx.update(self.spec.get("context", {}))
        return ctx


def _num(v: float) -> int | float:
    """Render integral floats as integers (PRISM accepts both; integers read better)."""
    return int(v) if float(v).is_integer() else float(v)


# ---------------------------------------------------------------------------------------------
# Loading


MAX_COST = 1e12  # costs are PRISM rewards; far below the 2^53 where doubles stop counting exactly
MAX_LEVEL = 8  # the paper's panels have levels 0..8 (0 % .. 80 % stiffness loss)


def prior_from_mode(mode: float, alpha: float = 2.0) -> Prior:
    """The paper's prior: Beta(alpha=2, beta) with the given mode, beta rounded to an integer."""
    beta = round((alpha - 1.0) / mode - alpha + 2.0)
    return Prior(alpha=alpha, beta=float(beta), mode=mode)


def _load_parameters(doc: Doc) -> dict[str, Parameter]:
    table = doc.table("parameters")
    if not table:
        raise doc.error("parameters", "must name at least one parameter")
    params: dict[str, Parameter] = {}
    for name in table:
        doc.identifier(f"parameters.{name}", name)
        base = f"parameters.{name}"
        doc.table(base)
        prior_t = doc.table(f"{base}.prior")
        unknown = set(prior_t) - {"alpha", "beta", "mode"}
        if unknown:
            raise doc.error(f"{base}.prior", f"unknown key(s) {', '.join(sorted(unknown))}",
                            hint="a prior has either alpha and beta, or mode")
        if "mode" in prior_t:
            if set(prior_t) != {"mode"}:
                raise doc.error(f"{base}.prior", "give either mode, or alpha and beta, not both")
            mode = doc.number(f"{base}.prior.mode", lo=0.0, hi=0.5, lo_open=True)
            prior = prior_from_mode(mode)
        else:
            a = doc.number(f"{base}.prior.alpha", lo=0.0, lo_open=True)
            b = doc.number(f"{base}.prior.beta", lo=0.0, lo_open=True)
            prior = Prior(alpha=a, beta=b)
        true_value = None
        if "true" in table[name]:
            true_value = doc.number(f"{base}.true", lo=0.0, hi=1.0, lo_open=True, hi_open=True)
        unknown = set(table[name]) - {"prior", "true"}
        if unknown:
            raise doc.error(base, f"unknown key(s) {', '.join(sorted(unknown))}", hint="allowed: prior, true")
        params[name] = Parameter(name=name, prior=prior, true_value=true_value)
    return params


def _load_manoeuvres(doc: Doc, params: dict[str, Parameter],
                     defaults: tuple[Manoeuvre, ...] = ()) -> tuple[Manoeuvre, ...]:
    """The scenario's manoeuvres; a model may supply defaults (each field can then be overridden)."""
    known = {m.name: m for m in defaults}
    table = doc.table("manoeuvres", {} if defaults else ...)
    if not table and not defaults:
        raise doc.error("manoeuvres", "must define at least one manoeuvre")
    names = list(known) + [n for n in table if n not in known]
    out = []
    for name in names:
        base = f"manoeuvres.{name}"
        doc.identifier(base, name)
        if name in table:
            doc.table(base)
            unknown = set(table[name]) - {"parameter", "cost", "move"}
            if unknown:
                raise doc.error(base, f"unknown key(s) {', '.join(sorted(unknown))}",
                                hint="allowed: parameter, cost, move")
        d = known.get(name)
        p = doc.string(f"{base}.parameter", d.parameter if d else ...)
        if p not in params:
            raise doc.error(f"{base}.parameter", f"names parameter {p!r}, which [parameters] does not define",
                            hint=f"defined: {', '.join(params)}")
        cost = doc.number(f"{base}.cost", d.cost if d else ..., lo=0.0, hi=MAX_COST)
        move = doc.integer(f"{base}.move", d.move if d else 1)
        out.append(Manoeuvre(name=name, parameter=p, cost=cost, move=move))
    return tuple(out)


def _load_damage(doc: Doc) -> Damage:
    doc.table("damage")
    doc.check_keys("damage", {"initial", "failure_level"})
    fl = doc.integer("damage.failure_level", MAX_LEVEL, lo=1, hi=MAX_LEVEL)
    init = doc.get("damage.initial", [0, 0])
    if not isinstance(init, list) or len(init) != 2 or any(isinstance(v, bool) or not isinstance(v, int) for v in init):
        raise doc.error("damage.initial", f"must be two integer levels [z1, z2], got {init!r}")
    for i, v in enumerate(init):
        if not 0 <= v < fl:
            raise doc.error("damage.initial", f"level {v} of panel {i + 1} is out of range",
                            hint=f"levels must be in 0..{fl - 1} (below the failure level {fl})")
    return Damage(initial=(init[0], init[1]), failure_level=fl)


def _load_verify(doc: Doc) -> VerifySettings:
    doc.table("verify", {})
    doc.check_keys("verify", {"estimator", "alpha", "epsilon", "threshold"})
    return VerifySettings(
        estimator=doc.string("verify.estimator", "cvar", choices=ESTIMATORS),
        alpha=doc.number("verify.alpha", 0.25, lo=0.0, hi=1.0, lo_open=True),
        epsilon=doc.number("verify.epsilon", 0.01, lo=0.0, hi=0.5, lo_open=True),   # the upper tail
        threshold=doc.number("verify.threshold", 0.99, lo=0.0, hi=1.0),
    )


def _load_monitor(doc: Doc) -> MonitorSettings:
    doc.table("monitor", {})
    doc.check_keys("monitor", {"steps", "seed", "mode", "sensing"})
    seed = doc.integer("monitor.seed", None, lo=0) if "seed" in doc.data.get("monitor", {}) else None
    return MonitorSettings(
        steps=doc.integer("monitor.steps", 200, lo=1),
        seed=seed,
        mode=doc.string("monitor.mode", "penalty", choices=MODES),
        sensing=doc.string("monitor.sensing", "exact", choices=SENSING),
    )


def _load_sensors(doc: Doc) -> tuple[dict[str, Any], dict[str, int | None]]:
    """[sensors] is checked field by field by the sensor model itself (verifier.sensors); the
    lines are kept so that its errors can name them."""
    if "sensors" not in doc.data:
        return {}, {}
    table = dict(doc.table("sensors"))
    return table, {k: doc.line_of(f"sensors.{k}") for k in table}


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
        raise doc.error("scenario.model", f"unknown model {model!r}",
                        hint=f"known models: {', '.join(sorted(MODEL_VALIDATORS))}")
    description = doc.string("scenario.description", "")
    extra_sections, default_manoeuvres, validate = MODEL_VALIDATORS[model]
    unknown = set(doc.data) - KNOWN_SECTIONS - extra_sections
    if unknown:
        s = sorted(unknown)[0]
        raise doc.error(s, f"unknown section [{s}]",
                        hint=f"sections are: {', '.join(sorted(KNOWN_SECTIONS | extra_sections))}")
    params = _load_parameters(doc)
    manoeuvres = _load_manoeuvres(doc, params, default_manoeuvres)
    damage = _load_damage(doc)
    failure_cost = 0.0
    if "failure" in doc.data:
        doc.table("failure")
        doc.check_keys("failure", {"cost"})
        failure_cost = doc.number("failure.cost", lo=0.0, hi=MAX_COST)
    verify = _load_verify(doc)
    monitor = _load_monitor(doc)
    sensors, sensors_lines = _load_sensors(doc)
    fields = {"damage": damage, "manoeuvres": manoeuvres, "parameters": params}
    spec = validate(doc, fields)
    scenario = Scenario(name=name, model=model, path=path, description=description, damage=damage,
                    manoeuvres=manoeuvres, failure_cost=failure_cost, parameters=params, verify=verify,
                    spec=spec, monitor=monitor, sensors=sensors, sensors_lines=sensors_lines)
    try:
        scenario.actions()
    except ValueError as e:     # two manoeuvres whose actions share a name: observations would be ambiguous
        raise doc.error("manoeuvres", str(e), hint="rename one of the manoeuvres") from None
    return scenario


