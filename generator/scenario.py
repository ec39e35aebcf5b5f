"""Scenario files (TOML): loading and validation.

A scenario fixes every structural value of a model (the grid, the damage levels, the costs) and
carries the Beta priors of the parameters and the verification settings. Every field is validated
here, and every error names the file, the line and the field.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

from verifier.core import contract
from verifier.core.errors import LimitError, ScenarioError, show_name, show_names
from verifier.core.options import ESTIMATORS, MODES, SENSING, TRIALS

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
        raise ScenarioError("this is a folder, not a scenario file", file=arg,
                            hint=f"give a .toml file or a bundled name ({', '.join(bundled_scenarios())})")
    if p.exists():
        return p
    bundled = models_dir() / (p.name if p.suffix == ".toml" else p.name + ".toml")
    if p.parent == Path(".") and bundled.exists():
        return bundled
    raise ScenarioError("no such scenario file", file=arg,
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
    family: str | None = None          # a band's parameter: the [parameters.NAME] it belongs to
    band: tuple[int, int] | None = None    # ... and its levels lo..hi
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
    credibility: float = 0.95     # the robust estimator's credible box holds this posterior mass


@dataclass(frozen=True)
class MonitorSettings:
    """[monitor]: how ``twinguard monitor`` flies the mission by default."""

    steps: int = 200                 # at most this many manoeuvres
    seed: int | None = None          # simulation seed (the command line's --seed wins)
    mode: str = "penalty"
    sensing: str = "exact"           # exact: the damage state is observed; strain: estimated from sensors
    trials: str = "per_panel"        # per_panel: a Bernoulli trial per panel and step; per_step: one per step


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
    laws: dict[str, DamageLaw] = field(default_factory=dict)   # manoeuvre class -> its damage law

    def law(self, name: str) -> DamageLaw:
        """The damage law of the class manoeuvres call ``name`` (state-invariant unless declared)."""
        if name in self.laws:
            return self.laws[name]
        return invariant_law(name, self.damage.failure_level)

    @property
    def state_dependent(self) -> bool:
        return any(law.state_dependent for law in self.laws.values())

    def truth_scenario(self) -> "Scenario | None":
        """The simulated asset's own model when it differs from the planner's: every parameter with
        ``true_bands`` becomes banded (NAME_b0, ... with the band's true value); None otherwise."""
        mismatched = {n: p for n, p in self.parameters.items() if p.true_bands}
        if not mismatched:
            return None
        params, laws = {}, dict(self.laws)
        for n, p in self.parameters.items():
            if n not in mismatched:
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
            ctx["flown"] = [{**f, **wing_terms(laws.get(f["parameter"]) or invariant_law(
                f["parameter"], self.damage.failure_level), self.damage)} for f in ctx["flown"]]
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
                "actions": self.actions(), **self._laws_context()}

    def _laws_context(self) -> dict:
        """The state-dependent damage laws (none for the paper's model): per class its form, the
        levels of each band's parameter, the growth factors and cap."""
        if not self.laws:
            return {}
        out = {}
        for name, law in self.laws.items():
            levels = {p: [z for z, q in enumerate(law.parameters) if q == p] for p in law.names}
            out[name] = {"form": law.form, "bands": {p: [zs[0], zs[-1]] for p, zs in levels.items()},
                         "factors": list(law.factors), "cap": law.cap}
        return {"damage_laws": out}

    @property
    def template(self) -> str:
        return f"{self.model}.prism.j2"

    def context(self) -> dict[str, Any]:
        """Everything a template may use; plain data only."""
        ctx = {
            "name": self.name,
            "damage": {"initial": list(self.damage.initial), "failure_level": self.damage.failure_level},
            "manoeuvres": [{"name": m.name, "parameter": m.parameter, "cost": _num(m.cost), "move": m.move,
                            **wing_terms(self.law(m.parameter), self.damage)}
                           for m in self.manoeuvres],
            "failure_cost": _num(self.failure_cost),
            "parameters": list(self.parameters),
        }
        ctx.update(self.spec.get("context", {}))
        return ctx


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
    return {"panel1": per_panel(contract.DAMAGE[0], damage.initial[0]),
            "panel2": per_panel(contract.DAMAGE[1], damage.initial[1]), "p_last": _term(*law.at(fl - 1))}


def used_parameters(laws: dict[str, DamageLaw], manoeuvres, damage: Damage) -> list[str]:
    """The model parameters the manoeuvres' laws use at levels the panels can reach (a band below
    the initial damage is never flown: the model does not declare it), each once, in order."""
    out: list[str] = []
    for m in manoeuvres:
        law = laws.get(m.parameter) or invariant_law(m.parameter, damage.failure_level)
        reach = {r[2] for z in damage.initial for r in _runs(law, z)}
        out += [p for p in law.names if p in reach and p not in out]
    return out


# ---------------------------------------------------------------------------------------------
# Loading


MAX_COST = 1e12  # costs are PRISM rewards; far below the 2^53 where doubles stop counting exactly
MAX_LEVEL = 8  # the paper's panels have levels 0..8 (0 % .. 80 % stiffness loss)


def prior_from_mode(mode: float, alpha: float = 2.0) -> Prior:
    """The paper's prior: Beta(alpha=2, beta) with the given mode, beta rounded to an integer."""
    beta = round((alpha - 1.0) / mode - alpha + 2.0)
    return Prior(alpha=alpha, beta=float(beta), mode=mode)


def _load_prior(doc: Doc, dotted: str, prior_t: Any, what: str = "") -> Prior:
    """A prior table {alpha, beta} or {mode} at ``dotted`` (``what``: its place in a list)."""
    if not isinstance(prior_t, dict):
        raise doc.error(dotted, f"{what}must be a table, got {type(prior_t).__name__}")
    unknown = set(prior_t) - {"alpha", "beta", "mode"}
    if unknown:
        raise doc.error(dotted, f"{what}unknown key(s) {show_names(sorted(unknown))}",
                        hint="a prior has either alpha and beta, or mode")
    if "mode" in prior_t:
        if set(prior_t) != {"mode"}:
            raise doc.error(dotted, f"{what}give either mode, or alpha and beta, not both")
        return prior_from_mode(doc.check_number(f"{dotted}.mode" if not what else dotted, prior_t["mode"],
                                                lo=0.0, hi=0.5, lo_open=True, what=what))
    if not what:
        return Prior(alpha=doc.number(f"{dotted}.alpha", lo=0.0, lo_open=True),
                     beta=doc.number(f"{dotted}.beta", lo=0.0, lo_open=True))
    for k in ("alpha", "beta"):
        if k not in prior_t:
            raise doc.error(dotted, f"{what}{k} is missing")
    return Prior(alpha=doc.check_number(dotted, prior_t["alpha"], lo=0.0, lo_open=True, what=f"{what}alpha "),
                 beta=doc.check_number(dotted, prior_t["beta"], lo=0.0, lo_open=True, what=f"{what}beta "))


def _per_band(doc: Doc, dotted: str, value: Any, n: int, one: Callable[[Any, str], Any]) -> list:
    """One value for every band, or a list of one value per band."""
    if isinstance(value, list):
        if len(value) != n:
            raise doc.error(dotted, f"gives {len(value)} value(s) for {n} band(s)",
                            hint="give one value for every band, or one per band")
        return [one(v, f"band {i}: ") for i, v in enumerate(value)]
    return [one(value, "")] * n


def _load_bands(doc: Doc, base: str, failure_level: int, key: str = "bands") -> list[tuple[int, int]]:
    """[[lo, hi], ...]: bands of levels in increasing order covering 0..failure_level-1 exactly once."""
    raw = doc.get(f"{base}.{key}")
    where = f"{base}.{key}"
    if not isinstance(raw, list) or not raw:
        raise doc.error(where, "must be a non-empty list of level ranges [[lo, hi], ...]")
    bands, seen = [], {}
    for i, b in enumerate(raw):
        if (not isinstance(b, list) or len(b) != 2
                or any(isinstance(v, bool) or not isinstance(v, int) for v in b) or b[0] > b[1]):
            raise doc.error(where, f"band {i} must be a range [lo, hi] of two integer levels with lo <= hi, got {b!r}")
        if b[0] < 0 or b[1] > failure_level - 1:
            raise doc.error(where, f"band {i} {b} leaves the levels 0..{failure_level - 1}",
                            hint=f"bands cover the levels below the failure level {failure_level}")
        if bands and b[0] <= bands[-1][1] and not any(z in seen for z in range(b[0], b[1] + 1)):
            raise doc.error(where, f"band {i} {b} comes before band {i - 1} {list(bands[-1])}",
                            hint="list the bands in increasing order of levels")
        for z in range(b[0], b[1] + 1):
            if z in seen:
                raise doc.error(where, f"level {z} is in band {seen[z]} and in band {i}",
                                hint="each level belongs to exactly one band")
            seen[z] = i
        bands.append((b[0], b[1]))
    missing = [z for z in range(failure_level) if z not in seen]
    if missing:
        raise doc.error(where, f"level {missing[0]} is in no band",
                        hint=f"the bands must cover every level 0..{failure_level - 1} exactly once")
    if len(bands) < 2:
        raise doc.error(where, "one band is the state-invariant model",
                        hint="drop bands (the parameter is then one q at every level), or give two or more")
    return bands


def _load_growth(doc: Doc, base: str, failure_level: int) -> tuple[tuple[float, ...], float]:
    raw = doc.get(f"{base}.growth")
    where = f"{base}.growth"
    if not isinstance(raw, list) or len(raw) != failure_level:
        raise doc.error(where, f"must list one factor per level 0..{failure_level - 1} ({failure_level} numbers)",
                        hint="q(z) = q * growth[z] at level z")
    factors = tuple(doc.check_number(where, v, lo=0.0, lo_open=True, what=f"level {z}: ")
                    for z, v in enumerate(raw))
    cap = doc.number(f"{base}.cap", 1.0, lo=0.0, hi=1.0, lo_open=True)
    return factors, cap


def _load_parameters(doc: Doc, failure_level: int = MAX_LEVEL) -> tuple[dict[str, Parameter], dict[str, "DamageLaw"]]:
    """The parameters of the model (a banded class gives one per band, NAME_b0, NAME_b1, ...) and
    the damage law of every class that manoeuvres may name."""
    table = doc.table("parameters")
    if not table:
        raise doc.error("parameters", "must name at least one parameter")
    params: dict[str, Parameter] = {}
    laws: dict[str, DamageLaw] = {}
    for name in table:
        doc.identifier(f"parameters.{name}", name)
        base = f"parameters.{name}"
        doc.table(base)
        entry = table[name]
        unknown = set(entry) - {"prior", "true", "bands", "growth", "cap", "true_bands"}
        if unknown:
            raise doc.error(base, f"unknown key(s) {show_names(sorted(unknown))}",
                            hint="allowed: prior, true (and bands, or growth and cap, or true_bands)")
        if "true_bands" in entry and ({"bands", "growth"} & set(entry)):
            raise doc.error(f"{base}.true_bands", "true_bands is for a state-invariant model of a banded asset",
                            hint="with bands or growth the model itself is state-dependent: drop true_bands")
        if "bands" in entry and ("growth" in entry or "cap" in entry):
            raise doc.error(f"{base}.bands", "give bands or growth, not both")
        if "cap" in entry and "growth" not in entry:
            raise doc.error(f"{base}.cap", "cap bounds a growth law: it needs growth")
        if "bands" in entry:
            bands = _load_bands(doc, base, failure_level)
            n = len(bands)
            priors = _per_band(doc, f"{base}.prior", doc.get(f"{base}.prior"), n,
                               lambda v, w: _load_prior(doc, f"{base}.prior", v, w))
            trues = [None] * n
            if "true" in entry:
                trues = _per_band(doc, f"{base}.true", entry["true"], n,
                                  lambda v, w: doc.check_number(f"{base}.true", v, lo=0.0, hi=1.0, lo_open=True,
                                                                hi_open=True, what=w))
            names = [f"{name}_b{i}" for i in range(n)]
            per_level = []
            for i, (lo, hi) in enumerate(bands):
                if names[i] in table:
                    raise doc.error(f"parameters.{names[i]}", f"{names[i]!r} is the name of band {i} of {name}",
                                    hint="rename the parameter")
                doc.identifier(base, names[i])
                params[names[i]] = Parameter(names[i], priors[i], trues[i], family=name, band=(lo, hi))
                per_level += [names[i]] * (hi - lo + 1)
            laws[name] = DamageLaw(name, "bands", tuple(per_level), (1.0,) * failure_level)
            continue
        if isinstance(entry.get("prior"), list):
            raise doc.error(f"{base}.prior", "one prior per band needs bands",
                            hint="give one prior table, or bands = [[lo, hi], ...]")
        doc.table(f"{base}.prior")
        prior = _load_prior(doc, f"{base}.prior", entry["prior"])
        true_value, true_bands = None, None
        if "true_bands" in entry:
            bands = _load_bands(doc, base, failure_level, "true_bands")
            if not isinstance(entry.get("true"), list):
                raise doc.error(f"{base}.true" if "true" in entry else f"{base}.true_bands",
                                "true_bands needs true = [one value per band]")
            trues = _per_band(doc, f"{base}.true", entry["true"], len(bands),
                              lambda v, w: doc.check_number(f"{base}.true", v, lo=0.0, hi=1.0, lo_open=True,
                                                            hi_open=True, what=w))
            true_bands = tuple((lo, hi, q) for (lo, hi), q in zip(bands, trues))
            true_value = trues[0]       # the asset's q at the lowest levels (the simulation uses the bands)
        elif "true" in entry:
            true_value = doc.number(f"{base}.true", lo=0.0, hi=1.0, lo_open=True, hi_open=True)
        params[name] = Parameter(name=name, prior=prior, true_value=true_value, true_bands=true_bands)
        if "growth" in entry:
            factors, cap = _load_growth(doc, base, failure_level)
            law = DamageLaw(name, "growth", (name,) * failure_level, factors, cap)
            if true_value is not None and true_value > law.scale_max:
                raise doc.error(f"{base}.true", f"true = {true_value:g} gives level {factors.index(max(factors))} "
                                f"a probability {true_value * max(factors):g} above the cap {cap:g}",
                                hint=f"the scale must be <= cap / max(growth) = {law.scale_max:g}")
            laws[name] = law
    return params, laws


def _load_manoeuvres(doc: Doc, params: dict[str, Any],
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
                raise doc.error(base, f"unknown key(s) {show_names(sorted(unknown))}",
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
    doc.check_keys("verify", {"estimator", "alpha", "epsilon", "threshold", "credibility"})
    return VerifySettings(
        estimator=doc.string("verify.estimator", "cvar", choices=ESTIMATORS),
        alpha=doc.number("verify.alpha", 0.25, lo=0.0, hi=1.0, lo_open=True),
        epsilon=doc.number("verify.epsilon", 0.01, lo=0.0, hi=0.5, lo_open=True),   # the upper tail
        threshold=doc.number("verify.threshold", 0.99, lo=0.0, hi=1.0),
        credibility=doc.number("verify.credibility", 0.95, lo=0.0, hi=1.0, lo_open=True, hi_open=True),
    )


def _load_monitor(doc: Doc) -> MonitorSettings:
    doc.table("monitor", {})
    doc.check_keys("monitor", {"steps", "seed", "mode", "sensing", "trials"})
    seed = doc.integer("monitor.seed", None, lo=0) if "seed" in doc.data.get("monitor", {}) else None
    return MonitorSettings(
        steps=doc.integer("monitor.steps", 200, lo=1),
        seed=seed,
        mode=doc.string("monitor.mode", "penalty", choices=MODES),
        sensing=doc.string("monitor.sensing", "exact", choices=SENSING),
        trials=doc.string("monitor.trials", "per_panel", choices=TRIALS),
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
        raise doc.error(s, f"unknown section [{show_name(s)}]",
                        hint=f"sections are: {', '.join(sorted(KNOWN_SECTIONS | extra_sections))}")
    damage = _load_damage(doc)      # first: a banded or growing parameter is defined over its levels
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
        raise doc.error("monitor.trials", "per_step counts one trial per step, which no band or level owns",
                        hint="state-dependent damage needs trials = \"per_panel\"")
    sensors, sensors_lines = _load_sensors(doc)
    fields = {"damage": damage, "manoeuvres": manoeuvres, "parameters": params, "laws": laws}
    spec = validate(doc, fields)
    scenario = Scenario(name=name, model=model, path=path, description=description, damage=damage,
                    manoeuvres=manoeuvres, failure_cost=failure_cost, parameters=params, verify=verify,
                    spec=spec, monitor=monitor, sensors=sensors, sensors_lines=sensors_lines, laws=laws)
    try:
        scenario.actions()
    except ValueError as e:     # two manoeuvres whose actions share a name: observations would be ambiguous
        raise doc.error("manoeuvres", str(e), hint="rename one of the manoeuvres") from None
    return scenario


