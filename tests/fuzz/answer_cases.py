"""Hypothesis strategies for the two classes of wrong answers of issue 24: models with several
initial states (``init ... endinit``) and properties with nested P/R operators.

The programs are small random walks over one variable ``s`` whose probabilities are simple
fractions (1/2, 1/3, 1/4, ...), so that inner values land exactly on the thresholds the formulas
use (1/2, 1/3, ...) -- the states Storm's approximate inner decisions got wrong. Each case says
what its properties mean only through Storm's exact engine (rational arithmetic), which
tests/fuzz/test_answers.py uses as the judge."""

from __future__ import annotations

from fractions import Fraction

from hypothesis import strategies as st

P_THRESHOLDS = [Fraction(0), Fraction(1), Fraction(1, 2), Fraction(1, 3), Fraction(1, 4), Fraction(2, 3)]
R_THRESHOLDS = [Fraction(0), Fraction(1), Fraction(2), Fraction(3), Fraction(5, 2)]
COMPARISONS = [">=", ">", "<=", "<"]


def _fraction(x: Fraction) -> str:
    return str(x.numerator) if x.denominator == 1 else f"{x.numerator}/{x.denominator}"


@st.composite
def answer_programs(draw) -> dict:
    """A PRISM MDP over ``s : [0..n]`` with one to three initial states, labels "a" and "b" and
    the state reward "r"; returns its text and its initial values of s."""
    n = draw(st.integers(2, 5))
    lines = ["mdp", "module m"]
    starts = sorted(draw(st.sets(st.integers(0, n), min_size=1, max_size=3)))
    several = len(starts) > 1 or draw(st.booleans())
    lines.append(f"  s : [0..{n}];" if several else f"  s : [0..{n}] init {starts[0]};")
    for k in range(n + 1):
        for c in range(draw(st.integers(1, 2))):
            m = draw(st.integers(1, 3))
            targets = draw(st.lists(st.integers(0, n), min_size=m, max_size=m, unique=True))
            weights = draw(st.lists(st.sampled_from([1, 1, 1, 2, 3]), min_size=m, max_size=m))
            total = sum(weights)
            update = " + ".join(f"{_fraction(Fraction(w, total))}:(s'={t})" for w, t in zip(weights, targets))
            lines.append(f"  [c{c}] s={k} -> {update};")
    lines.append("endmodule")
    if several:
        lines.append("init " + " | ".join(f"s={i}" for i in starts) + " endinit")
    a = draw(st.sets(st.integers(0, n), min_size=1, max_size=2))
    b = draw(st.sets(st.integers(0, n), min_size=1, max_size=3))
    lines.append('label "a" = ' + " | ".join(f"s={i}" for i in sorted(a)) + ";")
    lines.append('label "b" = ' + " | ".join(f"s={i}" for i in sorted(b)) + ";")
    lines.append('rewards "r"')
    lines += [f"  s={k} : {draw(st.sampled_from([0, 1, 1, 2]))};" for k in range(n + 1)]
    lines.append("endrewards")
    return {"text": "\n".join(lines) + "\n", "n": n, "starts": starts}


@st.composite
def state_formulas(draw, n: int, depth: int) -> str:
    """A state formula; at ``depth`` > 0 it may hold a bounded P or R operator."""
    kind = draw(st.sampled_from(["label", "label", "var", "not", "and", "or"] + ["op"] * (3 * (depth > 0))))
    if kind == "label":
        return draw(st.sampled_from(['"a"', '"b"']))
    if kind == "var":
        return f"s={draw(st.integers(0, n))}"
    if kind == "not":
        return f"!({draw(state_formulas(n, depth))})"
    if kind in ("and", "or"):
        op = "&" if kind == "and" else "|"
        return f"({draw(state_formulas(n, depth))} {op} {draw(state_formulas(n, depth))})"
    return draw(operators(n, depth - 1, bounded=True))


@st.composite
def paths(draw, n: int, depth: int) -> str:
    phi = draw(state_formulas(n, depth))
    form = draw(st.sampled_from(["F", "F", "X", "U", "F<=", "G"]))
    if form == "U":
        return f"{draw(state_formulas(n, depth))} U {phi}"
    if form == "F<=":
        return f"F<={draw(st.integers(0, 3))} {phi}"
    return f"{form} {phi}"


@st.composite
def operators(draw, n: int, depth: int, *, bounded: bool | None = None) -> str:
    """A P or R operator over a path whose state formulas nest operators up to ``depth`` deep:
    with a bound, a query (``=?``, then with min/max), or either (``bounded`` None)."""
    reward = draw(st.integers(0, 4)) == 0
    opt = draw(st.sampled_from(["min", "max", ""]))
    with_bound = draw(st.booleans()) if bounded is None else bounded
    if with_bound:
        value = draw(st.sampled_from(R_THRESHOLDS if reward else P_THRESHOLDS))
        rel = f"{draw(st.sampled_from(COMPARISONS))}{_fraction(value)}"
    else:
        opt, rel = opt or draw(st.sampled_from(["min", "max"])), "=?"
    if reward:
        return f'R{{"r"}}{opt}{rel} [F {draw(state_formulas(n, depth))}]'
    return f"P{opt}{rel} [{draw(paths(n, depth))}]"


@st.composite
def answer_cases(draw) -> dict:
    """A program and one to three properties, most of them nested."""
    prog = draw(answer_programs())
    props = draw(st.lists(operators(prog["n"], draw(st.integers(0, 2))), min_size=1, max_size=3, unique=True))
    return {
        **prog,
        "props": props,
        "exact": draw(st.booleans()),  # False: twinguard's exact fallback off, the vertex bounds alone
        "how": draw(st.sampled_from(["clirunner", "fork"])),
    }
