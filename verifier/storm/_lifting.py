"""Parameter lifting: a fixed scheduler's parametric chain checked over a whole box of parameters.

A deterministic memoryless scheduler (given as its local choice per state) is applied to the
parametric MDP; the induced parametric DTMC is what parameter lifting (stormpy.pars) checks. Its
extremum over the region is found by ``compute_extremal_value`` (a value attained at a point of the
region, so on the safe side of the extremum only as a witness), and then *certified*: ``verify``
proves the bound ``value -/+ slack`` for every valuation of the region; the slack grows until it is
proven (or the bound is given up). Storm requires a graph-preserving region that names every
parameter: endpoints strictly inside (0, 1), checked here before Storm sees them.

Measured limits (stormpy 2.0, notes/stormpy-2.0-cookbook.md §8): the ROBUST_PARAMETER_LIFTING engine
failed on some chains above ~200 states, so the default engine is used; a check of the paper's
3,266-state chain takes about a second per direction on this machine. The default engine cannot
tell that a region preserves the graph when a transition depends on several parameters
(``q_a*(1 - q_b)``: "requires a well-defined, graph-preserving region" even strictly inside (0, 1));
such a model's chains are proven by robust parameter lifting (:func:`engine_for`), which needs no
graph preservation (and took 0.1 s on a 1,335-state chain of the bundled rover).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import stormpy
import stormpy.pars

from twinguard.verifier.core.errors import TwinguardError, UsageError

from ._calls import call
from ._check import scheduler_choice
from ._handles import Model, Program, Region, Scheduler

if TYPE_CHECKING:
    from ._model import BuiltModel

OD = stormpy.logic.OptimizationDirection
SLACKS = (1.0, 4.0, 32.0, 1024.0)  # multiples of the precision tried to prove the bound


@dataclass
class Extremum:
    """The extremum of a chain's property over a region: ``value`` attained at ``point``, ``bound``
    proven by parameter lifting for every valuation (a lower bound of a minimum, an upper bound of a
    maximum; None when not proven)."""

    value: float
    point: dict[str, float]
    bound: float | None
    maximise: bool
    seconds: float

    def as_dict(self) -> dict:
        return {
            "value": self.value,
            "point": self.point,
            "bound": self.bound,
            "direction": "max" if self.maximise else "min",
            "seconds": self.seconds,
        }


def region(model: Model, box: dict[str, tuple[float, float]]) -> Region:
    """Storm's region of ``box`` (name -> (lo, hi)) for the parametric ``model``."""
    params = model.collect_all_parameters()
    names = {p.name for p in params}
    missing = sorted(names - set(box))
    if missing:
        raise UsageError(f"the region must bound every parameter; missing: {', '.join(missing)}")
    for name, (lo, hi) in box.items():
        if not 0.0 < lo <= hi < 1.0:
            raise UsageError(f"{name} in [{lo!r}, {hi!r}]: parameter lifting needs 0 < lo <= hi < 1")
    text = ",".join(f"{float(lo)!r}<={n}<={float(hi)!r}" for n, (lo, hi) in box.items() if n in names)
    return call(stormpy.pars.parse_region, text, params, what=f"parsing the region {text}")


_LAST_SET: list[tuple[Scheduler, np.ndarray]] = []  # (template, the choices it was last set to): one remembered


def set_choices(template: Scheduler, choices: np.ndarray) -> Scheduler:
    """``template`` (a deterministic Storm scheduler) edited in place to take ``choices`` (the local
    choice per state); returned. Python cannot construct a Storm scheduler, only edit one. The
    scheduler edited last is remembered with its choices (only this function edits schedulers
    here), so setting it to the same choices again -- the corners and the lifting of one plan --
    reads no state of it."""
    want = np.array(choices, dtype=np.int64, copy=True)
    if _LAST_SET and _LAST_SET[0][0] is template and np.array_equal(_LAST_SET[0][1], want):
        return template
    _LAST_SET.clear()
    chooser = stormpy.models.SchedulerChoice[float]
    for s, c in enumerate(want.tolist()):
        if not template.get_choice(s).defined or scheduler_choice(template, s) != c:
            template.set_choice(chooser(int(c)), s)
    _LAST_SET.append((template, want))
    return template


def parametric_chain(pmdp: Model, template: Scheduler, choices: np.ndarray, start: int | None = None) -> Model:
    """The parametric DTMC the deterministic scheduler ``choices`` (local choice per state) induces
    on ``pmdp`` from ``start`` (default: its initial state). ``template``: any Storm scheduler of a
    model with pmdp's numbering (an instantiation); it is edited in place (:func:`set_choices`)."""
    sched = set_choices(template, choices).to_value_type(stormpy.RationalFunction)
    if start is None:
        return call(pmdp.apply_scheduler, sched, what="applying the scheduler to the parametric model")
    saved = list(pmdp.initial_states)
    bits = stormpy.developer.storage.BitVector
    pmdp.set_initial_states(bits(pmdp.nr_states, [int(start)]))
    try:
        return call(pmdp.apply_scheduler, sched, what="applying the scheduler to the parametric model")
    finally:
        pmdp.set_initial_states(bits(pmdp.nr_states, [int(s) for s in saved]))


PLA = stormpy.pars.RegionCheckEngine.PARAMETER_LIFTING
ROBUST_PLA = stormpy.pars.RegionCheckEngine.ROBUST_PARAMETER_LIFTING


def engine_for(built: BuiltModel) -> object:
    """The lifting engine for ``built``'s chains (module docstring): PLA, or robust PLA where an
    entry depends on several parameters."""
    fns = built.functions()
    several = any(p is None or len(p.variables()) > 1 for p in fns.functions)
    return ROBUST_PLA if several else PLA


def engine_name(engine: object) -> str:
    return "robust parameter lifting" if engine == ROBUST_PLA else "parameter lifting"


def prove(
    chain: Model,
    formula: str,
    program: Program,
    reg: Region,
    *,
    upper: bool,
    bound: float,
    precision: float = 1e-6,
    engine: object = PLA,
) -> float | None:
    """The tightest of ``bound`` moved outwards by SLACKS x precision (relative) that parameter
    lifting proves for every valuation of ``reg`` (``formula`` <= it when ``upper``, >= it
    otherwise); None when none is proven. One lifting of the whole region per attempt, no refinement.
    Robust parameter lifting fails on some chains (stormpy 2.0: ``IndexError: map::at``); such a
    bound is not proven (None), and the caller's own sound bound stands."""
    for k in SLACKS:
        slack = k * precision * max(abs(bound), 1e-12) + 1e-15
        b = bound + slack if upper else max(0.0, bound - slack)
        text = formula.replace("=?", f"{'<=' if upper else '>='}{b!r}", 1)
        p = call(stormpy.parse_property, text, program, what=f"parsing {text}")
        try:
            proven = call(
                stormpy.pars.verify, chain, p, region=reg, region_engine=engine, what=f"proving {text} over the region"
            )
        except (IndexError, TwinguardError):
            if engine != ROBUST_PLA:
                raise
            return None
        if proven:
            return b
        if not upper and b == 0.0:
            return None
    return None


def extremum(
    chain: Model, formula: str, program: Program, reg: Region, *, maximise: bool, precision: float = 1e-6
) -> Extremum:
    """The extremum of ``formula`` (``P=? [..]`` or ``R{..}=? [..]``) of a parametric DTMC over
    ``reg``, certified (module docstring)."""
    t0 = time.perf_counter()
    prop = call(stormpy.parse_property, formula, program, what=f"parsing {formula}")
    v, where = call(
        stormpy.pars.compute_extremal_value,
        chain,
        prop,
        region=reg,
        direction=OD.MAXIMIZE if maximise else OD.MINIMIZE,
        precision=float(precision),
        absolute_precision=False,
        what=f"computing the extremum of {formula} over the region",
    )
    value = float(v)
    point = {k.name: float(x) for k, x in where.items()}
    bound: float | None = None
    for k in SLACKS:
        slack = k * precision * max(abs(value), 1e-12) + 1e-15
        b = value + slack if maximise else max(0.0, value - slack)
        op = "<=" if maximise else ">="
        text = formula.replace("=?", f"{op}{b!r}", 1)
        p = call(stormpy.parse_property, text, program, what=f"parsing {text}")
        if call(stormpy.pars.verify, chain, p, region=reg, what=f"proving {text} over the region"):
            bound = b
            break
    return Extremum(value=value, point=point, bound=bound, maximise=maximise, seconds=time.perf_counter() - t0)
