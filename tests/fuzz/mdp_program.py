"""Small PRISM MDP programs as Python data, written out as PRISM text and explored here, without
Storm: the fuzz tests' independent reference for what twinguard reports on a PRISM file.

An expression is a tree (:class:`Num`, :class:`Name`, :class:`Op`, :class:`Call`, :class:`Ite`) or
:class:`Raw` text -- a deliberately broken piece (``1/0``, an undefined name, 3000 parentheses)
whose meaning the reference does not claim to know. :func:`explore` builds the reachable state
space with exact fractions, or says why Storm must refuse the program (:class:`Invalid`), or that
it cannot tell (:class:`NoReference`). Storm's semantics followed: ``mod`` is the mathematical
modulo (``mod(-1, 3) = 2``), ``/`` is exact division, updates of one command are simultaneous, an
update outside a variable's range, a deadlock, a negative probability or a row that does not sum to
one are errors, a deadlock gets a self-loop, zero-probability branches are dropped, and a command
without probabilities has probability one."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction


class Invalid(Exception):
    """The program (or the options) is not a valid input: twinguard must refuse it."""


class NoReference(Exception):
    """The reference cannot say what the program means (a broken piece, too many states)."""


# -- expressions ----------------------------------------------------------------------------------


class Raw(str):
    """PRISM text the reference does not interpret."""

    def eval(self, env):
        raise NoReference(f"a raw piece: {self[:40]}")


@dataclass(frozen=True)
class Num:
    value: int | Fraction | bool

    def __str__(self):
        if isinstance(self.value, bool):
            return "true" if self.value else "false"
        if isinstance(self.value, Fraction) and self.value.denominator != 1:
            return f"{self.value.numerator}/{self.value.denominator}"
        return str(int(self.value)) if self.value >= 0 else f"({int(self.value)})"

    def eval(self, env):
        return self.value


@dataclass(frozen=True)
class Dec:
    """A decimal literal (``0.333``), exact."""

    text: str

    def __str__(self):
        return self.text

    def eval(self, env):
        return Fraction(self.text)


@dataclass(frozen=True)
class Label:
    """A label in a property (``"goal"``)."""

    name: str

    def __str__(self):
        return f'"{self.name}"'

    def eval(self, env):
        if str(self) not in env:
            raise Invalid(f"unknown label {self.name}")
        return env[str(self)]


@dataclass(frozen=True)
class Name:
    name: str

    def __str__(self):
        return self.name

    def eval(self, env):
        if self.name not in env:
            raise Invalid(f"unknown identifier {self.name}")
        v = env[self.name]
        if v is None:
            raise Invalid(f"constant {self.name} has no value")
        return v


_BINARY = {
    "+": lambda a, b: a + b,
    "-": lambda a, b: a - b,
    "*": lambda a, b: a * b,
    "/": lambda a, b: Fraction(a) / Fraction(b),
    "=": lambda a, b: a == b,
    "!=": lambda a, b: a != b,
    "<": lambda a, b: a < b,
    "<=": lambda a, b: a <= b,
    ">": lambda a, b: a > b,
    ">=": lambda a, b: a >= b,
    "&": lambda a, b: bool(a) and bool(b),
    "|": lambda a, b: bool(a) or bool(b),
}


def _wrap(e) -> str:
    return str(e) if isinstance(e, (Num, Name, Dec, Call, Label, Not)) else f"({e})"


@dataclass(frozen=True)
class Op:
    op: str
    a: object
    b: object

    def __str__(self):
        return f"{_wrap(self.a)}{self.op}{_wrap(self.b)}"

    def eval(self, env):
        a, b = self.a.eval(env), self.b.eval(env)
        if self.op == "/" and b == 0:
            raise Invalid("division by zero")
        return _BINARY[self.op](a, b)


@dataclass(frozen=True)
class Not:
    a: object

    def __str__(self):
        return f"!{_wrap(self.a)}"

    def eval(self, env):
        return not self.a.eval(env)


def _mod(a, b):
    if b == 0:
        raise Invalid("modulo by zero")
    return a % b  # Storm: mod(-1, 3) = 2, as Python


_CALLS = {"min": min, "max": max, "mod": _mod, "floor": math.floor, "ceil": math.ceil}


@dataclass(frozen=True)
class Call:
    fn: str
    args: tuple

    def __str__(self):
        return f"{self.fn}({','.join(str(a) for a in self.args)})"

    def eval(self, env):
        return _CALLS[self.fn](*(a.eval(env) for a in self.args))


@dataclass(frozen=True)
class Ite:
    cond: object
    then: object
    other: object

    def __str__(self):
        return f"({self.cond} ? {self.then} : {self.other})"

    def eval(self, env):
        return self.then.eval(env) if self.cond.eval(env) else self.other.eval(env)


# -- programs ---------------------------------------------------------------------------------------


@dataclass
class Command:
    action: str  # "" for [ ]
    guard: object
    branches: list  # [(probability expression or None, {variable: expression})]

    def __str__(self):
        parts = []
        for prob, assign in self.branches:
            upd = "&".join(f"({v}'={e})" for v, e in assign.items()) or "true"
            parts.append(upd if prob is None else f"{prob}:{upd}")
        return f"  [{self.action}] {self.guard} -> {' + '.join(parts)};"


@dataclass
class Program:
    kind: str = "mdp"
    consts: list = field(default_factory=list)  # [(line, name, value: int|Fraction|None|Raw, is_double)]
    variables: list = field(default_factory=list)  # [(name, lo, hi, init)] (expressions)
    booleans: list = field(default_factory=list)  # names, init false, never updated
    commands: list = field(default_factory=list)
    labels: list = field(default_factory=list)  # [(name, expression)]
    rewards: list | None = None  # [("action", action, value) | ("state", guard, value)]

    def text(self) -> str:
        lines = [self.kind] + [c[0] for c in self.consts] + ["module m"]
        lines += [f"  {v} : [{lo}..{hi}] init {init};" for v, lo, hi, init in self.variables]
        lines += [f"  {b} : bool init false;" for b in self.booleans]
        lines += [str(c) for c in self.commands] + ["endmodule"]
        lines += [f'label "{name}" = {expr};' for name, expr in self.labels]
        if self.rewards is not None:
            lines.append('rewards "cost"')
            for kind, what, value in self.rewards:
                lines.append(f"  [{what}] true : {value};" if kind == "action" else f"  {what} : {value};")
            lines.append("endrewards")
        return "\n".join(lines) + "\n"

    @property
    def label_names(self) -> set[str]:
        return {name for name, _ in self.labels}


@dataclass
class Explored:
    """The reachable MDP: states (tuples of variable values), per state its choices as (action,
    {successor index: probability}, reward), and the labels per state."""

    variables: list
    states: list
    choices: list
    labels: dict  # name -> set of state indices
    env_of: object  # state index -> evaluation environment
    rewards: bool = False  # does the program have its reward structure?

    branches: int = 0  # transitions counted per branch (before merging those with the same successor)

    @property
    def transitions(self) -> int:
        return sum(len(succ) for cs in self.choices for _, succ, _ in cs)

    @property
    def nr_choices(self) -> int:
        return sum(len(cs) for cs in self.choices)

    def holds(self, expr) -> set[int]:
        """The states where a state formula (an expression over variables and labels) holds."""
        out = set()
        for i in range(len(self.states)):
            v = expr.eval(self.env_of(i))
            if not isinstance(v, bool):
                raise Invalid("a state formula that is not Boolean")
            if v:
                out.add(i)
        return out


def constants_env(program: Program, consts: dict[str, str], params: dict[str, str]) -> dict:
    """The values of the program's constants with ``--const`` and ``--param`` given as strings,
    as Storm and twinguard take them (refusing what they refuse)."""
    env = {}
    declared = {c[1]: c for c in program.consts}
    for name in consts:
        if name not in declared:
            raise Invalid(f"--const names unknown constant {name}")
    for name in params:
        if name not in declared or declared[name][2] is not None or not declared[name][3]:
            raise Invalid(f"{name} is not a parameter")
    for line, name, value, is_double in program.consts:
        if isinstance(value, Raw):
            raise NoReference("a constant with a raw value")
        if value is not None:
            if name in consts:
                raise Invalid(f"constant {name} defined twice")
            env[name] = value
        elif is_double:
            if name not in params:
                raise Invalid(f"parameter {name} has no value")
            try:
                v = Fraction(params[name])
            except ValueError:
                raise Invalid(f"--param {name}={params[name]}") from None
            if not 0 <= v <= 1:
                raise Invalid(f"--param {name}={params[name]} is not a probability")
            env[name] = v
        else:
            if name not in consts:
                raise Invalid(f"constant {name} has no value")
            try:
                env[name] = int(consts[name])
            except ValueError:
                raise Invalid(f"--const {name}={consts[name]}") from None
    return env


def raw_pieces(node) -> list[Raw]:
    """The raw pieces anywhere in a program (or expression): Storm may refuse the program for any of
    them, evaluated or not."""
    if isinstance(node, Raw):
        return [node]
    if isinstance(node, (list, tuple)):
        return [r for x in node for r in raw_pieces(x)]
    if isinstance(node, dict):
        return [r for x in node.values() for r in raw_pieces(x)]
    if hasattr(node, "__dataclass_fields__"):
        return [r for name in node.__dataclass_fields__ for r in raw_pieces(getattr(node, name))]
    return []


def explore(program: Program, env: dict, *, limit: int = 20000) -> Explored:
    if program.kind != "mdp":
        raise NoReference(f"model type {program.kind!r}")
    if raw_pieces(program):
        raise NoReference(f"a raw piece: {raw_pieces(program)[0][:40]}")
    names = [v for v, *_ in program.variables]
    bounds, init = {}, []
    for v, lo, hi, start in program.variables:
        lo, hi, start = lo.eval(env), hi.eval(env), start.eval(env)
        if lo > hi:
            raise Invalid(f"empty range of {v}")
        if hi - lo > 10**6:
            raise NoReference("a huge range")
        if not lo <= start <= hi:
            raise Invalid(f"initial value of {v} outside its range")
        bounds[v] = (lo, hi)
        init.append(start)
    for c in program.commands:  # Storm substitutes the constants in every command first
        for prob, _ in c.branches:
            try:
                p = None if prob is None else prob.eval(env)
            except Invalid:  # (it depends on a variable)
                continue
            if p is not None and not 0 <= p <= 1:
                raise Invalid("a probability outside [0, 1] once the constants are substituted")
    base = dict(env, **{b: False for b in program.booleans})
    if program.rewards is not None:
        actions = {c.action for c in program.commands}
        for kind, what, _ in program.rewards:
            if kind == "action" and what not in actions:
                raise Invalid(f"a reward for action {what}, which no command has")

    def env_of_state(state):
        return dict(base, **dict(zip(names, state)))

    index = {tuple(init): 0}
    states, choices = [tuple(init)], []
    branches = 0
    i = 0
    while i < len(states):
        e = env_of_state(states[i])
        cs = []
        for c in program.commands:
            if not c.guard.eval(e):
                continue
            succ: dict[int, Fraction] = {}
            total = Fraction(0)
            for prob, assign in c.branches:
                p = Fraction(1) if prob is None else Fraction(prob.eval(e))
                if p < 0:
                    raise Invalid("a negative probability")
                total += p
                new = dict(zip(names, states[i]))
                for v, ex in assign.items():
                    new[v] = ex.eval(e)
                    if not bounds[v][0] <= new[v] <= bounds[v][1]:
                        raise Invalid(f"an update takes {v} out of its range")
                if p == 0:
                    continue
                branches += 1
                key = tuple(new[v] for v in names)
                if key not in index:
                    index[key] = len(states)
                    states.append(key)
                    if len(states) > limit:
                        raise NoReference(f"more than {limit} states")
                succ[index[key]] = succ.get(index[key], 0) + p
            if total != 1:
                raise Invalid("probabilities that do not sum to one")
            cs.append((c.action, succ, _reward(program, c.action, e)))
        if not cs:  # Storm fixes a deadlock with a self-loop (so does PRISM)
            cs.append(("", {i: Fraction(1)}, _reward(program, "", e)))
            branches += 1
        choices.append(cs)
        i += 1
    labels: dict[str, set[int]] = {}

    def env_at(k):
        return dict(env_of_state(states[k]), **{f'"{n}"': k in members for n, members in labels.items()})

    explored = Explored(names, states, choices, labels, env_at, program.rewards is not None, branches)
    for name, expr in program.labels:
        members = explored.holds(expr)
        if name in labels:
            raise Invalid(f"label {name} defined twice")
        labels[name] = members
    return explored


def one_value_ranges(program: Program, env: dict) -> list[str]:
    """The variables with a one-value range ([a..a]) that some command assigns (Storm then builds
    states the program cannot reach: tests/fuzz/known.py)."""
    out = []
    for v, lo, hi, _ in program.variables:
        try:
            single = lo.eval(env) == hi.eval(env)
        except (Invalid, NoReference):
            continue
        if single and any(v in assign for c in program.commands for _, assign in c.branches):
            out.append(v)
    return out


def _reward(program: Program, action: str, env) -> Fraction:
    """The reward of taking a command with ``action`` in a state: its state rewards plus its
    action rewards."""
    total = Fraction(0)
    for kind, what, value in program.rewards or ():
        if kind == "action" and what == action and action:
            total += value.eval(env)
        elif kind == "state" and what.eval(env):
            total += value.eval(env)
    return total
