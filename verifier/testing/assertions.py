"""Assertions about a scheduler's guarantees, for tests of one's own schedulers and models. Each
raises :class:`AssertionError` with a message that says what failed and where (the scheduler, the
state, the parameter point, the numbers and which computation gave them), and returns what it
computed, for further checks.

* :func:`assert_safety_at_least`, :func:`assert_cost_at_most` -- at one point, by the independent
  reference (:mod:`.reference`); only a bound that is proven passes (bounds that straddle the
  threshold fail as undecided).
* :func:`assert_safety_over_box` -- over a whole box of parameters, by twinguard's certified box
  evaluation (``twinguard evaluate --region``), cross-checked by the reference at the box's corners
  and at points sampled inside; the message names the worst point found.
* :func:`assert_storm_agrees` -- Storm's sound bounds on the scheduler's induced chain (``twinguard
  evaluate`` at a point) contain the reference values.
* :func:`assert_bounds_contain`, :func:`assert_verified` -- on numbers and reports already made.

Bad input (a scheduler that does not cover a state it reaches, an unknown parameter) is no failed
assertion but an error naming the problem (:class:`~twinguard.verifier.core.errors.UsageError`)."""

from __future__ import annotations

import os
import random
from collections.abc import Mapping
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.jsonread import loads
from twinguard.verifier.core.options import DEFAULT_PRECISION
from twinguard.verifier.planning import Box, parse_box
from twinguard.verifier.planning.evaluate import Evaluator

from .models import ModelSource, ReferenceModel, reference_model
from .policies import Policy, SchedulerLike, as_policy, as_stored
from .reference import Reference, reference_evaluation, show_point

SAFETY = "P[!crash U goal]"
BoxLike = Box | str | Mapping[str, tuple[float, float]]


def _interval(b: object) -> tuple[float, float]:
    if isinstance(b, Mapping):
        return float(b["lower"]), float(b["upper"])
    lo, hi = getattr(b, "lower", None), getattr(b, "upper", None)
    if lo is None or hi is None:
        raise UsageError(f"{b!r} has no lower and upper bound")
    return float(lo), float(hi)


def _show(b: Bounds) -> str:
    return f"[{b.lower!r}, {b.upper!r}]"


def _by(r: Reference) -> str:
    how = "exact rational elimination" if r.method == "exact" else "a scipy solve with a residual error bound"
    return f"reference: {how} of its induced chain, {r.chain_states} states"


def assert_bounds_contain(bounds: object, value: float | Fraction | object, *, what: str = "the value") -> None:
    """``bounds`` (a :class:`Bounds`, a ``{"lower", "upper"}`` mapping) contain ``value``: a
    number, or an interval known to contain the true value (then the two must overlap: disjoint
    sound intervals contradict each other)."""
    lo, hi = _interval(bounds)
    if isinstance(value, (int, float, Fraction)):
        if not lo <= value <= hi:
            side = (
                f"{float(value - hi):.3g} above the upper" if value > hi else f"{float(lo - value):.3g} below the lower"
            )
            raise AssertionError(f"{what}: the bounds [{lo!r}, {hi!r}] do not contain {float(value)!r} ({side} bound)")
        return
    vlo, vhi = _interval(value)
    if vhi < lo or vlo > hi:
        raise AssertionError(
            f"{what}: the bounds [{lo!r}, {hi!r}] and [{vlo!r}, {vhi!r}] do not overlap, so one of them "
            f"is wrong (both claim to contain the true value)"
        )


def assert_safety_at_least(
    model: ModelSource | ReferenceModel,
    scheduler: SchedulerLike,
    p: float,
    *,
    params: Mapping[str, float] | None = None,
    from_state: Mapping[str, int] | None = None,
    method: str = "auto",
) -> Reference:
    """The scheduler's safety P[!crash U goal] at ``params`` is proven >= ``p``."""
    r = reference_evaluation(model, scheduler, params, from_state=from_state, method=method)
    s = r.safety
    if s.lower >= p:
        return r
    if s.upper < p:
        raise AssertionError(
            f"{r.scheduler} is not safe enough: {SAFETY} {r.where} is {s.value!r} < {p!r} (bounds {_show(s)}; {_by(r)})"
        )
    raise AssertionError(f"{r.scheduler}: {SAFETY} {r.where} has bounds {_show(s)} that straddle {p!r}: undecided")


def assert_cost_at_most(
    model: ModelSource | ReferenceModel,
    scheduler: SchedulerLike,
    c: float,
    *,
    params: Mapping[str, float] | None = None,
    from_state: Mapping[str, int] | None = None,
    method: str = "auto",
) -> Reference:
    """The scheduler's expected cost until done at ``params`` is proven <= ``c``."""
    r = reference_evaluation(model, scheduler, params, from_state=from_state, method=method)
    e = r.cost
    if e.upper <= c:
        return r
    if e.lower > c:
        raise AssertionError(
            f"{r.scheduler} is too expensive: the expected cost {r.where} is {e.value!r} > {c!r} "
            f"(bounds {_show(e)}; {_by(r)})"
        )
    raise AssertionError(f"{r.scheduler}: the expected cost {r.where} has bounds {_show(e)} that straddle {c!r}")


@dataclass(frozen=True)
class Agreement:
    """The reference values beside Storm's sound bounds on the same induced chain."""

    reference: Reference
    storm_safety: Bounds
    storm_cost: Bounds


def _evaluator(m: ReferenceModel, policy: Policy, from_state, precision: float) -> Evaluator:
    return Evaluator(
        m.path, as_stored(policy, m), constants=m.constants, from_state=dict(from_state or {}), precision=precision
    )


def assert_storm_agrees(
    model: ModelSource | ReferenceModel,
    scheduler: SchedulerLike,
    *,
    params: Mapping[str, float] | None = None,
    from_state: Mapping[str, int] | None = None,
    precision: float = DEFAULT_PRECISION,
    method: str = "auto",
) -> Agreement:
    """Storm's sound safety and cost bounds for the scheduler at ``params`` (what ``twinguard
    evaluate`` reports) contain the reference values."""
    m = reference_model(model)
    policy = as_policy(scheduler, m)
    r = reference_evaluation(m, policy, params, from_state=from_state, method=method)
    at = _evaluator(m, policy, from_state, precision).at(r.params)
    where = f"{r.scheduler} {r.where}"
    assert_bounds_contain(at["safety"], r.safety, what=f"Storm's {SAFETY} of {where} vs the {_by(r)}")
    assert_bounds_contain(at["cost"], r.cost, what=f"Storm's expected cost of {where} vs the {_by(r)}")
    return Agreement(r, at["safety"], at["cost"])


@dataclass(frozen=True)
class BoxCheck:
    """What :func:`assert_safety_over_box` found: the certified bounds of the safety over the box,
    and the reference at every point it tried, the worst one (least safety) first."""

    box: Box
    certified: Bounds
    engine: str
    points: tuple[Reference, ...]

    @property
    def worst(self) -> Reference:
        return self.points[0]


def as_box(box: BoxLike, parameters: list[str]) -> Box:
    """A :class:`Box` from a box, ``--region`` text, or ``{name: (lo, hi)}`` (every parameter,
    0 < lo <= hi < 1)."""
    if isinstance(box, Box):
        return parse_box(box.region_text(), parameters, what="box")
    if isinstance(box, str):
        return parse_box(box, parameters, what="region")
    if isinstance(box, Mapping):
        text = ",".join(f"{float(lo)!r}<={n}<={float(hi)!r}" for n, (lo, hi) in box.items())
        return parse_box(text, parameters, what="box")
    raise UsageError(f"{box!r} is not a box", hint='give a Box, "LO<=NAME<=HI,...", or {name: (lo, hi)}')


def assert_safety_over_box(
    model: ModelSource | ReferenceModel,
    scheduler: SchedulerLike,
    p: float,
    box: BoxLike,
    *,
    samples: int = 8,
    seed: int = 0,
    from_state: Mapping[str, int] | None = None,
    precision: float = DEFAULT_PRECISION,
) -> BoxCheck:
    """The scheduler's safety is proven >= ``p`` at every point of ``box``, by twinguard's certified
    box evaluation (robust value iteration, and Storm's parameter lifting for a deterministic
    scheduler); the reference at the corners and at ``samples`` points drawn inside (seeded) must
    lie within the certified bounds. Needs a model where every probability is affine in one
    parameter and every scheduler ends in goal or crash almost surely."""
    m = reference_model(model)
    policy = as_policy(scheduler, m)
    b = as_box(box, m.parameters)
    over = _evaluator(m, policy, from_state, precision).over(b)
    certified: Bounds = over["safety"]
    rng = random.Random(seed)
    points = b.corners() + [{n: rng.uniform(lo, hi) for n, (lo, hi) in b.parameters.items()} for _ in range(samples)]
    refs = sorted(
        (reference_evaluation(m, policy, q, from_state=from_state) for q in points), key=lambda r: r.safety.lower
    )
    region = b.region_text()
    for r in refs:
        assert_bounds_contain(
            certified,
            r.safety,
            what=f"twinguard's certified {SAFETY} over {region} vs the {_by(r)} at {show_point(r.params)}",
        )
    worst = refs[0]
    found = f"the worst point found is {show_point(worst.params)} with {SAFETY} {_show(worst.safety)}"
    if worst.safety.upper < p:
        raise AssertionError(
            f"{worst.scheduler} is not safe enough over {region}: {found} < {p!r} ({_by(worst)}; {worst.where})"
        )
    if certified.lower < p:
        raise AssertionError(
            f"{worst.scheduler}: {SAFETY} >= {p!r} over {region} is not proven: the certified lower bound is "
            f"{certified.lower!r} ({over['engine']}); {found}, {len(refs)} points tried"
        )
    return BoxCheck(b, certified, str(over["engine"]), tuple(refs))


def _document(x: object) -> tuple[Mapping | None, str]:
    """A report as data: a path to report.json (or its run folder, or an evaluate --json file), a
    mapping, or None for an object (read by attribute)."""
    if isinstance(x, (str, os.PathLike)):
        path = Path(x)
        if path.is_dir():
            path = path / "report.json"
        try:
            return loads(path.read_text()), str(path)
        except (OSError, ValueError) as e:
            raise UsageError(f"{path}: cannot read the report: {e}") from None
    return (x, "the report") if isinstance(x, Mapping) else (None, type(x).__name__)


def assert_verified(report_or_result: object) -> None:
    """A verification's verdict is "holds" and its certificate (if it has one) agrees: a
    ``twinguard verify`` report (report.json, its folder, or the data), an ``evaluate --json``
    document with a threshold, or a result object with ``verdict`` (and ``certificate``)."""
    doc, name = _document(report_or_result)
    get = (lambda k: doc.get(k)) if doc is not None else (lambda k: getattr(report_or_result, k, None))
    verdict, cert = get("verdict"), get("certificate")
    if verdict is None:
        raise UsageError(f"{name} has no verdict", hint="verify with a threshold, or evaluate with --threshold")
    if cert is not None:
        ok = cert.get("ok") if isinstance(cert, Mapping) else getattr(cert, "ok", None)
        checks = cert.get("checks", []) if isinstance(cert, Mapping) else getattr(cert, "checks", [])
        if ok is False:
            failed = [str(c.get("check", "?")) for c in checks if isinstance(c, Mapping) and not c.get("ok", True)]
            raise AssertionError(f"{name}: the certificate disagrees: {', '.join(failed) or 'a check failed'}")
    if verdict != "holds":
        line = get("verdict_line")
        if line is None:
            safety, threshold = get("safety") or get("scheduler_safety"), get("threshold")
            line = f"{SAFETY} in {list(_interval(safety))} against threshold {threshold!r}" if safety else ""
        raise AssertionError(f"{name}: the verdict is {verdict!r}, not 'holds'" + (f": {line}" if line else ""))
