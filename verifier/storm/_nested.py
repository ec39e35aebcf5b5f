"""Nested probability and reward operators (``P>=0.9 [F Pmax<=0.5 [F "a"]]``), settled soundly.

Storm decides an inner bound on the approximate value its solver computes: a state whose inner
value lies on the inner threshold (or within the solver's precision of it) lands on either side,
and the outer result, however tight its own bounds, is then the value of another formula. Here
each inner operator is computed bottom up with sound bounds at every state, which splits the states
into those that surely satisfy it (``must``), those that may (``may``), and the others. The outer
operator is then checked with the inner one replaced by a label on ``must`` or on ``may``. An
operator occurs in a state formula under ``!``, ``&`` and ``|`` only, so the outer value is
monotone in each occurrence's set (increasing or decreasing), and the true value lies between the
checks at the vertices: every choice of must or may for each occurrence that is undecided
somewhere. Where no state is undecided there is one check, the one Storm makes with exact inner
values. A probability bound of 0 or 1 (``P>0``, ``P>=1``, ...) is decided by Storm's graph
analyses, exactly, and is kept as Storm decides it. Where some state stays undecided, a model of
up to EXACT_MAX_STATES states is decided by Storm's exact engine instead (rational arithmetic: the
inner bounds are decided on exact values); larger ones keep the bounds over the vertices, which
then straddle what the undecided states could change (an inconclusive verdict, never a wrong one).

The formulas are handled as the text Storm prints for them (canonical: ``Pmax<=1/2 [F "a"]``,
expressions in parentheses), and re-parsed against the program after the substitution."""

from __future__ import annotations

import ast
import itertools
import math
import re
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import stormpy

from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.errors import ModelError, StormFailure, UsageError

from ._calls import call, storm_log
from ._handles import Environment, Model, Program

# an operator with a bound as Storm prints it: head, optimisation, comparison, threshold, " ["
_BOUNDED = re.compile(r'(?<![\w"])(P|R(?:\{"[^"]*"\})?)(min|max)?(<=|<|>=|>)([-(0-9][^\[\]"A-Za-z]*?)\s*\[')
# any operator (P, R, LRA, S, T, ...; bounded or a query): what a nested one looks like
_ANY_OPERATOR = re.compile(
    r'(?<![\w"])([A-Z]+(?:\{"[^"]*"\})?)(min|max)?(=\?|(?:<=|<|>=|>)[-(0-9][^\[\]"A-Za-z]*?)\s*\['
)
EXACT_MAX_STATES = 2000  # an undecided nested property is decided exactly (rationals) up to this size
MAX_VERTICES = 64  # checks of one operator: 2 ** (its occurrences of undecided inner operators)
LABEL = "__twinguard_inner_"


def _closing(text: str, start: int) -> int:
    """The index of the ``]`` that closes the ``[`` at ``start`` (quoted names skipped)."""
    depth, i, quoted = 0, start, False
    while i < len(text):
        c = text[i]
        if c == '"':
            quoted = not quoted
        elif not quoted and c == "[":
            depth += 1
        elif not quoted and c == "]":
            depth -= 1
            if depth == 0:
                return i
        i += 1
    raise ValueError(f"unbalanced brackets in {text!r}")


def children(body: str) -> list[tuple[int, int]]:
    """The bounded P/R operators directly inside ``body`` (not inside one another): (start, end)."""
    out: list[tuple[int, int]] = []
    pos = 0
    while True:
        m = _BOUNDED.search(body, pos)
        if m is None:
            return out
        end = _closing(body, m.end() - 1) + 1
        out.append((m.start(), end))
        pos = end


def is_nested(formula) -> bool:
    """Does the operator hold another operator (P or R with a bound, or any other)?"""
    text = str(formula)
    return _ANY_OPERATOR.search(text[text.index("[") + 1 : -1]) is not None


def _number(text: str) -> Fraction:
    """A threshold as Storm prints it (``1/2``, ``(1 / 3)``, ``-(1)``), exactly."""

    def value(node) -> Fraction:
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)):
            return Fraction(str(node.value))
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return -value(node.operand)
        if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Div, ast.Mult, ast.Add, ast.Sub)):
            a, b = value(node.left), value(node.right)
            ops = {ast.Div: lambda: a / b, ast.Mult: lambda: a * b, ast.Add: lambda: a + b, ast.Sub: lambda: a - b}
            return ops[type(node.op)]()
        raise ValueError(text)

    try:
        return value(ast.parse(text.strip(), mode="eval").body)
    except (SyntaxError, ValueError, ZeroDivisionError):
        raise UsageError(f"a nested operator's bound {text.strip()!r} is not a number twinguard can read") from None


@dataclass
class _Operator:
    head: str  # P or R{"name"}
    opt: str | None  # min / max as written
    comparison: str | None
    threshold: Fraction | None
    body: str

    @classmethod
    def parse(cls, text: str) -> _Operator:
        m = _BOUNDED.match(text)
        if m is None:  # a query (the top operator): HEADopt=? [body]
            q = re.match(r'(P|R(?:\{"[^"]*"\})?)(min|max)?=\?\s*\[', text)
            if q is None or not text.endswith("]"):
                raise ValueError(f"not an operator: {text!r}")
            return cls(q.group(1), q.group(2), None, None, text[q.end() : -1])
        return cls(m.group(1), m.group(2), m.group(3), _number(m.group(4)), text[m.end() : -1])

    @property
    def direction(self) -> str:
        """min/max: as written, else (a bound on an MDP holds for every scheduler) min for >= and >."""
        return self.opt or ("min" if self.comparison in (">=", ">") else "max")

    @property
    def qualitative(self) -> bool:
        return self.head == "P" and self.threshold in (0, 1)

    def query(self, body: str) -> str:
        return f"{self.head}{self.direction}=? [{body}]"

    def bounded(self, body: str) -> str:
        return f"{self.head}{self.opt or ''}{self.comparison}{self.threshold} [{body}]"


@dataclass
class _Context:
    """The copy of the model the inner labels are added to, and what the checks need."""

    model: Model
    program: Program
    env: Environment
    rounding: float
    what: str
    labels: int = 0
    cache: dict = field(default_factory=dict)

    def label(self, states: np.ndarray) -> str:
        key = states.tobytes()
        if key not in self.cache:
            name = f"{LABEL}{self.labels}"
            self.labels += 1
            self.model.labeling.add_label(name)
            bits = stormpy.developer.storage.BitVector(self.model.nr_states, np.flatnonzero(states).tolist())
            self.model.labeling.set_states(name, bits)
            self.cache[key] = f'"{name}"'
        return self.cache[key]

    def check(self, text: str):
        prop = call(
            stormpy.parse_properties, text, self.program, what=f"parsing {text} ({self.what})", error=UsageError
        )[0]
        return call(
            stormpy.model_checking,
            self.model,
            prop,
            environment=self.env,
            only_initial_states=False,
            what=f"checking {text} ({self.what})",
            error=UsageError,
        )


def _vertices(ctx: _Context, body: str) -> list[str]:
    """``body`` with each inner operator replaced by the label of its must or may set: one text per
    vertex (an inner operator decided at every state has one choice)."""
    kids = children(body)
    options = []
    for a, b in kids:
        must, may = _sets(ctx, body[a:b])
        options.append([ctx.label(must)] if np.array_equal(must, may) else [ctx.label(must), ctx.label(may)])
    count = math.prod(len(o) for o in options)
    if count > MAX_VERTICES:
        raise UsageError(
            f"{ctx.what}: {int(math.log2(count))} nested operators are undecided at some state "
            f"(their value lies on their bound within the solver's precision); twinguard checks up to "
            f"{int(math.log2(MAX_VERTICES))}",
            hint="move the inner thresholds off the values, or check the inner operators on their own",
        )
    out = []
    for choice in itertools.product(*options):
        text, last = [], 0
        for (a, b), name in zip(kids, choice):
            text += [body[last:a], name]
            last = b
        out.append("".join(text) + body[last:])
    left = _ANY_OPERATOR.search(out[0])
    if left:
        raise UsageError(
            f"{ctx.what}: a nested {left.group(1)} operator is not supported",
            hint="nested P and R operators with a bound are; write the others as properties of their own",
        )
    return out


def _bounds(ctx: _Context, op: _Operator, body: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(values, lower, upper) at every state of the quantitative operator on ``body``: Storm's sound
    bounds, widened by the rounding estimate (and a probability kept in [0, 1])."""
    r = ctx.check(op.query(body))
    n = ctx.model.nr_states
    if not (r.has_lower_bounds() and r.has_upper_bounds()):
        raise ModelError(
            f"Storm's sound engine gave {op.query(body)} values without sound bounds, so twinguard cannot "
            f"decide the nested property {ctx.what}",
            hint="this happens e.g. for a minimal expected reward with a zero-reward loop",
        )
    values = np.fromiter(r.get_value_vector(), dtype=np.float64, count=n)
    lo = np.fromiter(r.get_lower_bound_vector(), dtype=np.float64, count=n)
    hi = np.fromiter(r.get_upper_bound_vector(), dtype=np.float64, count=n)
    lo = np.where((lo == 0.0) | np.isinf(lo), lo, np.nextafter(lo - ctx.rounding * np.abs(lo), -np.inf))
    hi = np.where(np.isinf(hi), hi, np.nextafter(hi + ctx.rounding * np.abs(hi), np.inf))
    if op.head == "P":
        lo, hi = np.maximum(lo, 0.0), np.minimum(hi, 1.0)
    return values, np.minimum(lo, values), np.maximum(hi, values)


def _sets(ctx: _Context, text: str) -> tuple[np.ndarray, np.ndarray]:
    """(must, may) of an inner operator with a bound: the states that surely / possibly satisfy it."""
    op = _Operator.parse(text)
    if op.threshold is None or op.comparison is None:
        raise ValueError(f"not a bounded operator: {text!r}")
    n = ctx.model.nr_states
    must, may = np.ones(n, bool), np.zeros(n, bool)
    for body in _vertices(ctx, op.body):
        if op.qualitative:  # Storm's graph analysis: exact
            r = ctx.check(op.bounded(body))
            sat = np.zeros(n, bool)
            sat[list(r.get_truth_values_vector())] = True  # a BitVector iterates its set bits
            sure = possible = sat
        else:
            _, lo, hi = _bounds(ctx, op, body)
            b = float(op.threshold)
            sure, possible = {
                ">=": (lo >= b, hi >= b),
                ">": (lo > b, hi > b),
                "<=": (hi <= b, lo <= b),
                "<": (hi < b, lo < b),
            }[op.comparison]
        must &= sure
        may |= possible
    return must, may


def _enclosing(x: Fraction | float) -> Bounds:
    """The doubles around an exact rational value (equal when it is one; infinity stays infinity)."""
    if x == math.inf:
        return Bounds(math.inf, math.inf, math.inf)
    v = float(x)
    lo = v if Fraction(v) <= x else math.nextafter(v, -math.inf)
    hi = v if Fraction(v) >= x else math.nextafter(v, math.inf)
    return Bounds(v, lo, hi)


def _rational(text: str) -> Fraction | float:
    """An exact value as Storm prints it (``1/2``, ``inf`` for an infinite expected reward)."""
    return math.inf if text == "inf" else Fraction(text)


def _exact(model, program, formula, what: str) -> dict[int, Bounds] | None:
    """The query at every initial state by Storm's exact engine (rational arithmetic, inner bounds
    decided on exact values) on the model rebuilt in rationals, for models up to EXACT_MAX_STATES
    states whose states can be matched by their variable values; None where that is not done."""
    if model.nr_states > EXACT_MAX_STATES or not model.has_state_valuations():
        return None
    prop = call(stormpy.parse_properties, str(formula), program, what=f"parsing {what}", error=UsageError)[0]
    try:
        with storm_log():
            exact = stormpy.build_model[stormpy.Rational](
                program, options=stormpy.BuilderOptions([prop, prop], build_full=True)
            )
    except RuntimeError:
        return None
    if exact.nr_states != model.nr_states or not exact.has_state_valuations():
        return None
    index = {str(exact.state_valuations.to_json(s)): s for s in range(exact.nr_states)}
    init = [int(s) for s in model.initial_states]
    where = [index.get(str(model.state_valuations.to_json(s))) for s in init]
    if None in where:
        return None
    try:
        r = stormpy.model_checking(exact, prop, environment=stormpy.environments.exact(), only_initial_states=False)
        values = [_rational(str(r.get_value(s))) for s in where]
    except (RuntimeError, ValueError, ZeroDivisionError):  # e.g. an infinite expected reward
        return None
    return {s: _enclosing(x) for s, x in zip(init, values)}


def check_nested(
    model, program, formula, env, *, storm_values: dict[int, float], rounding: float, what: str
) -> dict[int, Bounds]:
    """A query whose path formula holds bounded P/R operators, at every initial state: sound bounds
    over the vertices (module docstring). ``storm_values``: Storm's own answer per initial state
    (inner bounds decided on its approximate values), the reported value where it lies inside the
    bounds (else the nearest bound); with one vertex, that vertex's value. Where some inner
    operator is undecided at some state, a small model is decided exactly instead (:func:`_exact`),
    if the exact values lie in the sound bounds (they must: else it is a Storm failure)."""
    ctx = _Context(type(model)(model), program, env, rounding, what)  # a copy: the labels are the check's
    top = _Operator.parse(str(formula))
    vertices = _vertices(ctx, top.body)
    init = [int(s) for s in model.initial_states]
    lows, highs, first = [], [], None
    for body in vertices:
        v, lo, hi = _bounds(ctx, top, body)
        lows.append(lo[init])
        highs.append(hi[init])
        first = v[init] if first is None else first
    assert first is not None  # there is a vertex
    lo, hi = np.min(lows, axis=0), np.max(highs, axis=0)
    values = first if len(vertices) == 1 else np.array([storm_values[s] for s in init])
    out = {s: Bounds(float(min(max(v, a), b)), float(a), float(b)) for s, v, a, b in zip(init, values, lo, hi)}
    if len(vertices) == 1:
        return out
    exact = _exact(model, program, formula, what)
    if exact is None:
        return out
    for s, b in exact.items():
        if not out[s].lower <= b.value <= out[s].upper:
            raise StormFailure(
                f"Storm's exact engine gives {what} the value {b.value!r} at state {s}, outside its sound "
                f"bounds [{out[s].lower!r}, {out[s].upper!r}]"
            )
    return exact
