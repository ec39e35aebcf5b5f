"""The sections of a scenario file read and validated one by one ([damage], [parameters] with
their bands and growth laws, [manoeuvres], [verify], [monitor], [sensors]); every error names the
file, the line and the field (:class:`twinguard.generator._toml.Doc`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from twinguard.verifier.core.errors import show_names
from twinguard.verifier.core.options import ESTIMATORS, MODES, SENSING, TRIALS, probability_problem

from ._fields import VERIFY_DEFAULTS, Damage, DamageLaw, Manoeuvre, MonitorSettings, Parameter, Prior, VerifySettings
from ._toml import Doc

# ---------------------------------------------------------------------------------------------
# Loading


T = TypeVar("T")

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
        raise doc.error(
            dotted,
            f"{what}unknown key(s) {show_names(sorted(unknown))}",
            hint="a prior has either alpha and beta, or mode",
        )
    if "mode" in prior_t:
        if set(prior_t) != {"mode"}:
            raise doc.error(dotted, f"{what}give either mode, or alpha and beta, not both")
        return prior_from_mode(
            doc.check_number(
                f"{dotted}.mode" if not what else dotted, prior_t["mode"], lo=0.0, hi=0.5, lo_open=True, what=what
            )
        )
    if not what:
        return Prior(
            alpha=doc.number(f"{dotted}.alpha", lo=0.0, lo_open=True),
            beta=doc.number(f"{dotted}.beta", lo=0.0, lo_open=True),
        )
    for k in ("alpha", "beta"):
        if k not in prior_t:
            raise doc.error(dotted, f"{what}{k} is missing")
    return Prior(
        alpha=doc.check_number(dotted, prior_t["alpha"], lo=0.0, lo_open=True, what=f"{what}alpha "),
        beta=doc.check_number(dotted, prior_t["beta"], lo=0.0, lo_open=True, what=f"{what}beta "),
    )


def _true(doc: Doc, dotted: str, v: Any, what: str) -> float:
    """A true damage probability: strictly inside (0, 1), and one Storm can read (not subnormal)."""
    q = doc.check_number(dotted, v, lo=0.0, hi=1.0, lo_open=True, hi_open=True, what=what)
    problem = probability_problem(q)
    if problem:
        raise doc.error(dotted, f"{what}{problem}")
    return q


def _per_band(doc: Doc, dotted: str, value: Any, n: int, one: Callable[[Any, str, str], T]) -> list[T]:
    """One value for every band, or a list of one value per band; ``one(value, what, dotted)``
    reads one of them (``what``: its place in the list)."""
    if isinstance(value, list):
        if len(value) != n:
            raise doc.error(
                dotted,
                f"gives {len(value)} value(s) for {n} band(s)",
                hint="give one value for every band, or one per band",
            )
        return [one(v, f"band {i}: ", dotted) for i, v in enumerate(value)]
    return [one(value, "", dotted)] * n


def _load_bands(doc: Doc, base: str, failure_level: int, key: str = "bands") -> list[tuple[int, int]]:
    """[[lo, hi], ...]: bands of levels in increasing order covering 0..failure_level-1 exactly once."""
    raw = doc.get(f"{base}.{key}")
    where = f"{base}.{key}"
    if not isinstance(raw, list) or not raw:
        raise doc.error(where, "must be a non-empty list of level ranges [[lo, hi], ...]")
    bands: list[tuple[int, int]] = []
    seen: dict[int, int] = {}
    for i, b in enumerate(raw):
        if (
            not isinstance(b, list)
            or len(b) != 2
            or any(isinstance(v, bool) or not isinstance(v, int) for v in b)
            or b[0] > b[1]
        ):
            raise doc.error(where, f"band {i} must be a range [lo, hi] of two integer levels with lo <= hi, got {b!r}")
        if b[0] < 0 or b[1] > failure_level - 1:
            raise doc.error(
                where,
                f"band {i} {b} leaves the levels 0..{failure_level - 1}",
                hint=f"bands cover the levels below the failure level {failure_level}",
            )
        if bands and b[0] <= bands[-1][1] and not any(z in seen for z in range(b[0], b[1] + 1)):
            raise doc.error(
                where,
                f"band {i} {b} comes before band {i - 1} {list(bands[-1])}",
                hint="list the bands in increasing order of levels",
            )
        for z in range(b[0], b[1] + 1):
            if z in seen:
                raise doc.error(
                    where,
                    f"level {z} is in band {seen[z]} and in band {i}",
                    hint="each level belongs to exactly one band",
                )
            seen[z] = i
        bands.append((b[0], b[1]))
    missing = [z for z in range(failure_level) if z not in seen]
    if missing:
        raise doc.error(
            where,
            f"level {missing[0]} is in no band",
            hint=f"the bands must cover every level 0..{failure_level - 1} exactly once",
        )
    if len(bands) < 2:
        raise doc.error(
            where,
            "one band is the state-invariant model",
            hint="drop bands (the parameter is then one q at every level), or give two or more",
        )
    return bands


def _load_growth(doc: Doc, base: str, failure_level: int) -> tuple[tuple[float, ...], float]:
    raw = doc.get(f"{base}.growth")
    where = f"{base}.growth"
    if not isinstance(raw, list) or len(raw) != failure_level:
        raise doc.error(
            where,
            f"must list one factor per level 0..{failure_level - 1} ({failure_level} numbers)",
            hint="q(z) = q * growth[z] at level z",
        )
    factors = tuple(doc.check_number(where, v, lo=0.0, lo_open=True, what=f"level {z}: ") for z, v in enumerate(raw))
    cap = doc.number(f"{base}.cap", 1.0, lo=0.0, hi=1.0, lo_open=True)
    return factors, cap


def _load_parameters(doc: Doc, failure_level: int = MAX_LEVEL) -> tuple[dict[str, Parameter], dict[str, DamageLaw]]:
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
            raise doc.error(
                base,
                f"unknown key(s) {show_names(sorted(unknown))}",
                hint="allowed: prior, true (and bands, or growth and cap, or true_bands)",
            )
        if "true_bands" in entry and ({"bands", "growth"} & set(entry)):
            raise doc.error(
                f"{base}.true_bands",
                "true_bands is for a state-invariant model of a banded asset",
                hint="with bands or growth the model itself is state-dependent: drop true_bands",
            )
        if "bands" in entry and ("growth" in entry or "cap" in entry):
            raise doc.error(f"{base}.bands", "give bands or growth, not both")
        if "cap" in entry and "growth" not in entry:
            raise doc.error(f"{base}.cap", "cap bounds a growth law: it needs growth")
        if "bands" in entry:
            bands = _load_bands(doc, base, failure_level)
            n = len(bands)
            priors = _per_band(
                doc,
                f"{base}.prior",
                doc.get(f"{base}.prior"),
                n,
                lambda v, w, dotted: _load_prior(doc, dotted, v, w),
            )
            trues: Sequence[float | None] = [None] * n
            if "true" in entry:
                trues = _per_band(
                    doc,
                    f"{base}.true",
                    entry["true"],
                    n,
                    lambda v, w, dotted: _true(doc, dotted, v, w),
                )
            names = [f"{name}_b{i}" for i in range(n)]
            per_level = []
            for i, (lo, hi) in enumerate(bands):
                if names[i] in table:
                    raise doc.error(
                        f"parameters.{names[i]}",
                        f"{names[i]!r} is the name of band {i} of {name}",
                        hint="rename the parameter",
                    )
                doc.identifier(base, names[i])
                params[names[i]] = Parameter(names[i], priors[i], trues[i], family=name, band=(lo, hi))
                per_level += [names[i]] * (hi - lo + 1)
            laws[name] = DamageLaw(name, "bands", tuple(per_level), (1.0,) * failure_level)
            continue
        if isinstance(entry.get("prior"), list):
            raise doc.error(
                f"{base}.prior",
                "one prior per band needs bands",
                hint="give one prior table, or bands = [[lo, hi], ...]",
            )
        doc.table(f"{base}.prior")
        prior = _load_prior(doc, f"{base}.prior", entry["prior"])
        true_value: float | None = None
        true_bands: tuple[tuple[int, int, float], ...] | None = None
        if "true_bands" in entry:
            bands = _load_bands(doc, base, failure_level, "true_bands")
            if not isinstance(entry.get("true"), list):
                raise doc.error(
                    f"{base}.true" if "true" in entry else f"{base}.true_bands",
                    "true_bands needs true = [one value per band]",
                )
            band_trues = _per_band(
                doc,
                f"{base}.true",
                entry["true"],
                len(bands),
                lambda v, w, dotted: _true(doc, dotted, v, w),
            )
            true_bands = tuple((lo, hi, q) for (lo, hi), q in zip(bands, band_trues))
            true_value = band_trues[0]  # the asset's q at the lowest levels (the simulation uses the bands)
        elif "true" in entry:
            true_value = _true(doc, f"{base}.true", doc.get(f"{base}.true"), "")
        params[name] = Parameter(name=name, prior=prior, true_value=true_value, true_bands=true_bands)
        if "growth" in entry:
            factors, cap = _load_growth(doc, base, failure_level)
            law = DamageLaw(name, "growth", (name,) * failure_level, factors, cap)
            if true_value is not None and true_value > law.scale_max:
                raise doc.error(
                    f"{base}.true",
                    f"true = {true_value:g} gives level {factors.index(max(factors))} "
                    f"a probability {true_value * max(factors):g} above the cap {cap:g}",
                    hint=f"the scale must be <= cap / max(growth) = {law.scale_max:g}",
                )
            laws[name] = law
    return params, laws


def _load_manoeuvres(doc: Doc, params: dict[str, Any], defaults: tuple[Manoeuvre, ...] = ()) -> tuple[Manoeuvre, ...]:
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
                raise doc.error(
                    base, f"unknown key(s) {show_names(sorted(unknown))}", hint="allowed: parameter, cost, move"
                )
        d = known.get(name)
        p = doc.string(f"{base}.parameter", d.parameter if d else ...)
        if p not in params:
            raise doc.error(
                f"{base}.parameter",
                f"names parameter {p!r}, which [parameters] does not define",
                hint=f"defined: {', '.join(params)}",
            )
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
            raise doc.error(
                "damage.initial",
                f"level {v} of panel {i + 1} is out of range",
                hint=f"levels must be in 0..{fl - 1} (below the failure level {fl})",
            )
    return Damage(initial=(init[0], init[1]), failure_level=fl)


def _load_verify(doc: Doc) -> VerifySettings:
    doc.table("verify", {})
    doc.check_keys("verify", {"estimator", "alpha", "epsilon", "threshold", "credibility"})
    return VerifySettings(
        estimator=doc.string("verify.estimator", VERIFY_DEFAULTS.estimator, choices=ESTIMATORS),
        alpha=doc.number("verify.alpha", VERIFY_DEFAULTS.alpha, lo=0.0, hi=1.0, lo_open=True),
        epsilon=doc.number("verify.epsilon", VERIFY_DEFAULTS.epsilon, lo=0.0, hi=0.5, lo_open=True),  # the upper tail
        threshold=doc.number("verify.threshold", VERIFY_DEFAULTS.threshold, lo=0.0, hi=1.0),
        credibility=doc.number(
            "verify.credibility", VERIFY_DEFAULTS.credibility, lo=0.0, hi=1.0, lo_open=True, hi_open=True
        ),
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
    """[sensors] is checked field by field by the sensor model itself (twinguard.verifier.sensors); the
    lines are kept so that its errors can name them."""
    if "sensors" not in doc.data:
        return {}, {}
    table = dict(doc.table("sensors"))
    return table, {k: doc.line_of(f"sensors.{k}") for k in table}
