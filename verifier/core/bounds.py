"""A value with sound lower and upper bounds, and the one verdict rule every part of twinguard
applies to such bounds (verify, the monitor's decisions, user properties, the reports)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

VERDICTS = ("holds", "violated", "inconclusive")

_SATISFIED = {">=": lambda v, b: v >= b, ">": lambda v, b: v > b, "<=": lambda v, b: v <= b, "<": lambda v, b: v < b}


@dataclass(frozen=True)
class Bounds:
    """A value with sound lower and upper bounds (Storm's, or an exact value with lower = upper)."""

    value: float
    lower: float
    upper: float

    @classmethod
    def of(cls, bounded: Any) -> Bounds:
        """From anything with ``value`` (and optionally ``lower``/``upper``), or a plain number."""
        v = float(bounded.value) if hasattr(bounded, "value") else float(bounded)
        lo = getattr(bounded, "lower", None)
        hi = getattr(bounded, "upper", None)
        lo = v if lo is None else float(lo)
        hi = v if hi is None else float(hi)
        return cls(v, min(lo, v), max(hi, v))

    @classmethod
    def exact(cls, v: float) -> Bounds:
        return cls(float(v), float(v), float(v))

    @classmethod
    def of_dict(cls, d: dict) -> Bounds:
        return cls(d["value"], d["lower"], d["upper"])

    @property
    def width(self) -> float:
        return self.upper - self.lower

    def as_dict(self) -> dict:
        return {"value": self.value, "lower": self.lower, "upper": self.upper}


def compare(lower: float, upper: float, comparison: str, bound: float) -> str:
    """The verdict of ``value <comparison> bound`` for a value known to lie in [lower, upper]:
    holds when every value in the interval satisfies it, violated when none does, otherwise
    inconclusive -- never decided inside the bounds."""
    sat = _SATISFIED[comparison]
    lo, hi = sat(lower, bound), sat(upper, bound)
    return "holds" if lo and hi else ("violated" if not lo and not hi else "inconclusive")


def verdict_of(b: Bounds | dict, threshold: float) -> str:
    """holds / violated / inconclusive for P >= threshold, from sound bounds."""
    lower, upper = (b["lower"], b["upper"]) if isinstance(b, dict) else (b.lower, b.upper)
    return compare(lower, upper, ">=", threshold)


def exact_verdict(x: Any, threshold: float) -> str:
    """holds / violated for P >= threshold from an exact value (a Fraction: compared exactly, with
    the threshold's double as the rational it is); never inconclusive."""
    from fractions import Fraction

    return "holds" if Fraction(x) >= Fraction(threshold) else "violated"


def safety_clause(verdict: str, safety: dict, threshold: float, what: str = "min-cost scheduler") -> str:
    """The verdict line's words for a scheduler's safety against the threshold."""
    rel = {"holds": ">=", "violated": "<", "inconclusive": "straddles"}[verdict]
    return f"{what} P[!crash U goal] in [{safety['lower']:.6f}, {safety['upper']:.6f}] {rel} threshold {threshold:g}"
