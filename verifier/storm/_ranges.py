"""Where a parameter may be probed: the one rule every part of twinguard that instantiates a
parametric model at a point of its own choosing follows (the affine arrays' probes, the robust
planner's template scheduler, the mission model's structure, a robust box's ends).

A parameter's admissible range is read from the program: every update probability that depends on
that parameter alone and is affine in it (``q``, ``1-q``, ``3*q``, ``1-3*q``: a growth law's levels)
must lie in [0, 1], which bounds the parameter -- ``3*q`` to [0, 1/3]. Probabilities that depend on
the state or on several parameters are not read (the instantiated model's own row check still
refuses a value that breaks them). A probe lies strictly inside the range, so that no transition
appears or vanishes: at a fraction t in [1/2, 1] of the largest power of two below the range's upper
end -- exact in binary, so the coefficients the probes recover come out exact (0.5, 0.25, 0.3125
for a range ending at 1, as before growth laws) -- or, where that would fall below the lower end,
inside the range itself."""

from __future__ import annotations

import math
from fractions import Fraction

import stormpy

from ._calls import STORM_ERRORS

Range = tuple[Fraction, Fraction]


def _at(expression, variable, manager, x: Fraction) -> Fraction:
    e = expression.substitute({variable: manager.rational(stormpy.Rational(f"{x.numerator}/{x.denominator}"))})
    return Fraction(str(e.evaluate_as_rational()))


def parameter_ranges(prog) -> dict[str, Range]:
    """Per parameter (undefined ``double`` constant) the interval of values at which every update
    probability affine in it alone lies in [0, 1] (module docstring); [0, 1] when none bounds it
    further; an empty interval (lo > hi) when no value does."""
    try:
        flat = prog.substitute_constants().substitute_formulas()
    except STORM_ERRORS:
        flat = prog
    manager = flat.expression_manager
    params = {c.name: c.expression_variable for c in flat.get_undefined_constants() if str(c.type) == "rational"}
    ranges = {name: (Fraction(0), Fraction(1)) for name in params}
    seen: set[str] = set()
    for module in flat.modules:
        for command in module.commands:
            for update in command.updates:
                e = update.probability_expression
                text = str(e)
                if text in seen:
                    continue
                seen.add(text)
                names = {v.name for v in e.get_variables()}
                if len(names) != 1 or not names <= set(params):
                    continue
                (name,) = names
                try:
                    a, half, b = (_at(e, params[name], manager, Fraction(x)) for x in (0, Fraction(1, 2), 1))
                except (*STORM_ERRORS, ValueError, ZeroDivisionError):
                    continue
                slope = b - a
                if half != a + slope / 2 or slope == 0:  # not affine (p*p, ...) or constant
                    continue
                ends = sorted(((0 - a) / slope, (1 - a) / slope))
                lo, hi = ranges[name]
                ranges[name] = (max(lo, ends[0]), min(hi, ends[1]))
    return ranges


def probe(lo: Fraction | float, hi: Fraction | float, t: float) -> float:
    """A probe strictly inside (lo, hi) at fraction ``t`` in [1/2, 1] (module docstring)."""
    lo, hi = float(lo), float(hi)
    if not 0.5 <= t <= 1.0:
        raise ValueError(f"a probe's fraction must lie in [1/2, 1], got {t}")
    if hi <= lo:  # no interior: the model is valid at one point at most
        return lo
    u = 2.0 ** math.floor(math.log2(hi))
    if u >= hi:
        u /= 2.0
    if u / 2.0 > lo:
        return u * t
    return lo + (hi - lo) * (t - 0.25)
