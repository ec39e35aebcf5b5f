"""The credible box of independent Beta posteriors, and boxes given by the user.

For n parameters with independent posteriors, the box B = I_1 x ... x I_n whose intervals each hold
c^(1/n) of their posterior holds exactly c of the joint posterior. Each I_k is the equal-tailed
interval [F^-1(t), F^-1(1 - t)] with t = (1 - c^(1/n)) / 2. Its endpoints are kept strictly inside
(0, 1): Storm's parameter lifting needs a graph-preserving region, and a q of 0 or 1 removes
transitions. An endpoint that rounds to 0 or 1 (a posterior squeezed against an edge) is moved to
1e-12 / 1 - 1e-12, which only enlarges the box (its mass stays >= c). Where a parameter's admissible
range ends below 1 (a growth law's scale, storm._ranges), its interval is cut to the range: the q
beyond it are no model at all, and the box's mass says what is left.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from twinguard.verifier.core import risk
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.options import check_credibility, probability_problem

EDGE = 1e-12  # the closest an endpoint may come to 0 or 1


@dataclass(frozen=True)
class Box:
    """Per parameter a closed interval [lo, hi] strictly inside (0, 1); ``mass`` is the joint
    posterior mass it holds (None for a box given by hand), ``level`` each interval's own mass."""

    parameters: dict  # name -> (lo, hi)
    mass: float | None = None
    level: float | None = None
    credibility: float | None = None

    @property
    def names(self) -> list[str]:
        return list(self.parameters)

    def lo(self, name: str) -> float:
        return self.parameters[name][0]

    def hi(self, name: str) -> float:
        return self.parameters[name][1]

    def corners(self) -> list[dict[str, float]]:
        out: list[dict[str, float]] = [{}]
        for name, (lo, hi) in self.parameters.items():
            out = [{**c, name: v} for c in out for v in ((lo,) if lo == hi else (lo, hi))]
        return out

    def contains(self, q: dict[str, float]) -> bool:
        return all(self.lo(n) <= q[n] <= self.hi(n) for n in self.parameters)

    def region_text(self) -> str:
        """Storm's region syntax, every endpoint as its shortest exact decimal."""
        return ",".join(f"{lo!r}<={n}<={hi!r}" for n, (lo, hi) in self.parameters.items())

    def as_dict(self) -> dict:
        out: dict[str, object] = {
            "parameters": {n: [lo, hi] for n, (lo, hi) in self.parameters.items()},
            "mass": self.mass,
        }
        if self.credibility is not None:
            out.update(credibility=self.credibility, level=self.level, kind="equal-tailed")
        return out


def _limits(name: str, ranges: dict | None) -> tuple[float, float]:
    """The closest a box may come to the ends of a parameter's admissible range (strictly inside:
    storm._ranges; (0, 1) where no range is known), EDGE away."""
    lo, hi = (0.0, 1.0) if not ranges or name not in ranges else (float(x) for x in ranges[name])
    return lo + EDGE, hi - EDGE


def credible_box(posteriors: dict[str, risk.Beta], credibility: float, ranges: dict | None = None) -> Box:
    """The box of equal-tailed intervals at level c^(1/n) (module docstring). ``ranges``: each
    parameter's admissible range (a growth law's scale is at most 1 / its largest factor); an
    interval reaching beyond it is cut to it, and the box's ``mass`` is then what is left."""
    c = check_credibility(credibility)
    if not posteriors:
        raise UsageError("the model has no parameters: a credible box needs at least one")
    n = len(posteriors)
    level = c ** (1.0 / n)
    tail = (1.0 - level) / 2.0
    params, mass = {}, 1.0
    for name, d in posteriors.items():
        lo = risk.quantile(d, tail)
        hi = risk.upper_quantile(d, tail)
        least, most = _limits(name, ranges)
        lo, hi = min(max(lo, least), most), max(min(hi, most), least)
        params[name] = (lo, max(lo, hi))
        mass *= risk.cdf(d, params[name][1]) - risk.cdf(d, lo)
    return Box(parameters=params, mass=mass, level=level, credibility=c)


def box_mass(box: Box, posteriors: dict[str, risk.Beta]) -> float:
    """The joint posterior mass of a box (independent posteriors)."""
    m = 1.0
    for name, (lo, hi) in box.parameters.items():
        d = posteriors[name]
        m *= risk.cdf(d, hi) - risk.cdf(d, lo)
    return m


_BOUND = re.compile(r"^\s*([-+0-9.eE]+)\s*<=\s*([A-Za-z_][A-Za-z0-9_]*)\s*<=\s*([-+0-9.eE]+)\s*$")


def parse_box(text: str, parameters: list[str], *, what: str = "--region", ranges: dict | None = None) -> Box:
    """``"0.01<=q_gen<=0.05,0.05<=q_agg<=0.2"``: every parameter once, 0 < lo <= hi < 1, and inside
    the parameter's admissible range (``ranges``, storm._ranges) where one is given."""
    params = {}
    for k, part in enumerate(text.split(","), 1):
        m = _BOUND.match(part)
        if not m:
            raise UsageError(
                f"{what}: item {k} {part.strip()!r} is not LO<=NAME<=HI",
                hint='write e.g. "0.01<=q_gen<=0.05,0.05<=q_agg<=0.2"',
            )
        name = m.group(2)
        try:
            lo, hi = float(m.group(1)), float(m.group(3))
        except ValueError:
            raise UsageError(f"{what}: item {k} {part.strip()!r} has a bound that is not a number") from None
        if name in params:
            raise UsageError(f"{what}: parameter {name} is given twice")
        if name not in parameters:
            raise UsageError(
                f"{what}: {name} is not a parameter of the model", hint=f"parameters: {', '.join(parameters) or 'none'}"
            )
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo <= hi < 1.0):
            raise UsageError(
                f"{what}: {name} in [{lo:g}, {hi:g}] must satisfy 0 < LO <= HI < 1",
                hint="parameter lifting needs every value strictly inside (0, 1)",
            )
        problem = probability_problem(lo)
        if problem:
            raise UsageError(f"{what}: {name} >= {m.group(1)}: {problem}")
        if ranges and name in ranges:
            least, most = (float(x) for x in ranges[name])
            if not least < lo <= hi < most:
                raise UsageError(
                    f"{what}: {name} in [{lo:g}, {hi:g}] leaves its admissible range ({least:.6g}, {most:.6g}), "
                    f"where every probability of the model that depends on {name} lies in (0, 1)",
                    hint=f"keep {least:.6g} < LO <= HI < {most:.6g}",
                )
        params[name] = (lo, hi)
    missing = [p for p in parameters if p not in params]
    if missing:
        raise UsageError(f"{what} must bound every parameter; missing: {', '.join(missing)}")
    return Box(parameters={p: params[p] for p in parameters})


def point_box(q: dict[str, float]) -> Box:
    return Box(parameters={n: (float(v), float(v)) for n, v in q.items()})
