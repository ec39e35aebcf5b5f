"""Hypothesis strategies for the PRISM fuzzing: small random MDP programs (tests/fuzz/mdp_program.py)
-- variables with ranges, guarded commands, labels "goal"/"crash"/"done", rewards "cost", constants
and a parameter -- now and then with a broken piece (1/0, an undefined name, 3000 nested
parentheses, an enormous label, probabilities below 0 or above 1, a parameter in a guard); and
properties, most of them structured (:class:`Prop`, with their meaning) and some raw text."""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

from hypothesis import strategies as st

from tests.fuzz.mdp_program import Call, Command, Dec, Ite, Label, Name, Not, Num, Op, Program, Raw

BROKEN = [
    "1/0",
    "zz",
    "(" * 3000 + "1" + ")" * 3000,
    "s/0",
    "p",
    "N",
    "-1",
    "1e400",
    "true",
    "2**3",
    "s'",
    "max()",
    "floor(1/0)",
    "pow(2, 1000)",
    "mod(s, 0)",
    "\"goal\"",
]
small_int = st.integers(-1, 6)
CONST_N = [("const int N = 3;", 3), ("const int N;", None), ("const int N = 2;", 2), ("const N = 4;", 4)] * 3 + [
    ("const int N = -1;", -1),
    ("const int N = 99999999999;", 99999999999),
]
CONST_P = [("const double p;", None)] * 6 + [
    ("const double p = 0.3;", Fraction(3, 10)),
    ("const double p = 1.5;", Fraction(3, 2)),
    ("const double p = 1/0;", Raw("1/0")),
]


def one_in(draw, n: int) -> bool:
    """True about once in n draws (a middle value: Hypothesis favours the ends of a range)."""
    return draw(st.integers(0, n - 1)) == n // 2


@st.composite
def expressions(draw, names, depth=2, broken=False):
    """An integer expression over ``names``."""
    if broken and one_in(draw, 20):
        return Raw(draw(st.sampled_from(BROKEN)))
    leaf = st.one_of(small_int.map(Num), st.sampled_from(names).map(Name))
    if depth == 0 or one_in(draw, 3):
        return draw(leaf)
    a = draw(expressions(names, depth - 1, broken))
    b = draw(expressions(names, depth - 1, broken))
    form = draw(st.integers(0, 8))
    return [
        Op("+", a, b),
        Op("-", a, b),
        Op("*", a, b),
        Call("min", (a, b)),
        Call("max", (a, b)),
        Call("mod", (a, Num(3))),
        Ite(Op("<", a, b), a, b),
        Call("floor", (Op("/", a, Num(2)),)),
        Call("ceil", (Op("/", a, Num(3)),)),
    ][form]


@st.composite
def guards(draw, names, broken=False):
    if broken and one_in(draw, 20):
        return Raw(draw(st.sampled_from(BROKEN + ["p>0.5", "s=p"])))
    parts = []
    for _ in range(draw(st.integers(1, 2))):
        op = draw(st.sampled_from(["=", "!=", "<", "<=", ">", ">="]))
        # mostly a threshold on one variable (the shape of real models), else any expression
        rhs = Num(draw(st.integers(0, 5))) if not one_in(draw, 3) else draw(expressions(names, 1, broken))
        parts.append(Op(op, Name(draw(st.sampled_from(names))), rhs))
    if len(parts) == 2 and draw(st.booleans()):
        return Op(draw(st.sampled_from(["&", "|"])), parts[0], parts[1])
    return parts[0]


@st.composite
def probabilities(draw, k, params, broken=False) -> list:
    """k probabilities that sum to one (as fractions, decimals or p and 1-p), or now and then not."""
    if broken and one_in(draw, 10):
        return [
            Raw(draw(st.sampled_from(["-0.2", "1.5", "1/0", "0.3", "2*p", "p*p", "1e-400", "0"]))) for _ in range(k)
        ]
    if params and k == 2 and draw(st.booleans()):
        p = Name(draw(st.sampled_from(params)))
        pp, half = Op("*", p, p), Op("/", p, Num(2))
        return draw(
            st.sampled_from([[p, Op("-", Num(1), p)], [pp, Op("-", Num(1), pp)], [half, Op("-", Num(1), half)]])
        )
    weights = [draw(st.integers(1, 5)) for _ in range(k)]
    total = sum(weights)
    if draw(st.booleans()):
        return [Num(Fraction(w, total)) for w in weights]
    values = [round(w / total, 3) for w in weights[:-1]]
    return [Dec(str(v)) for v in values] + [Dec(f"{1 - sum(values):.3f}")]


@st.composite
def prism_programs(draw) -> Program:
    broken = one_in(draw, 3)
    names = ["s", "t", "u"][: draw(st.integers(1, 3))]
    prog = Program(kind="mdp" if not one_in(draw, 8) else draw(st.sampled_from(["dtmc", "ctmc", "pomdp", ""])))
    if draw(st.booleans()):
        line, value = draw(st.sampled_from(CONST_N))
        prog.consts.append((line, "N", value, False))
    params = []
    if draw(st.booleans()):
        line, value = draw(st.sampled_from(CONST_P))
        prog.consts.append((line, "p", value, True))
        params.append("p")
    ranges = {}
    for v in names:
        lo = draw(st.integers(0, 2))
        width = draw(st.integers(1, 5)) if not one_in(draw, 6) else 0
        hi = Name("N") if prog.consts and prog.consts[0][1] == "N" and one_in(draw, 3) else Num(lo + width)
        init = Num(lo) if not one_in(draw, 4) else draw(st.sampled_from([hi, Num(-1), Num(lo + 1)]))
        prog.variables.append((v, Num(lo), hi, init))
        ranges[v] = (Num(lo), hi)
    if one_in(draw, 4):
        prog.booleans.append("b")
    # half the programs are shaped like a mission: goal is s at its top, crash the last variable at
    # its top; commands move s up or damage the last variable, and only at goal or crash may the
    # model stay (values strictly between 0 and 1 are common then); the others are anything
    shaped = len(names) > 1 and draw(st.booleans())
    if shaped:
        goal = Op(">=", Name("s"), ranges["s"][1])
        crash = Op(">=", Name(names[-1]), ranges[names[-1]][1])
    for i in range(draw(st.integers(1, 5))):
        k = draw(st.integers(2 if shaped else 1, 3))
        branches = []
        for j, pr in enumerate(draw(probabilities(k, params, broken))):
            assign = {}
            for v in draw(st.lists(st.sampled_from(names), min_size=1, max_size=2, unique=True)):
                # mostly a step of the variable (a walk through the range), else any expression
                e = (
                    Op("+", Name(v), Num(draw(st.sampled_from([1, 1, 2, -1, -1, -2, 3]))))
                    if not one_in(draw, 3)
                    else draw(expressions(names, 1, broken))
                )
                assign[v] = e if one_in(draw, 8) else Call("min", (ranges[v][1], Call("max", (ranges[v][0], e))))
            if shaped and j < 2:  # progress, or damage
                v = "s" if j == 0 else names[-1]
                assign = {v: Call("min", (ranges[v][1], Op("+", Name(v), Num(draw(st.sampled_from([1, 1, 2]))))))}
            branches.append((pr if k > 1 or draw(st.booleans()) else None, assign))
        action = draw(st.sampled_from([f"a{i}", f"a{i}", "a0", ""]))
        guard = draw(guards(names, broken))
        if shaped:
            guard = Not(Op("|", goal, crash)) if draw(st.booleans()) else Op("&", Not(Op("|", goal, crash)), guard)
        prog.commands.append(Command(action, guard, branches))
    if not shaped:
        goal, crash = draw(guards(names, broken)), draw(guards(names, broken))
    if not one_in(draw, 4):
        prog.commands.append(Command("stay", Op("|", goal, crash) if shaped else Num(True), [(None, {})]))
    prog.labels += [("goal", goal), ("crash", crash)]
    if draw(st.booleans()):
        prog.labels.append(("done", Op("|", goal, crash)))
    if broken and one_in(draw, 5):
        prog.labels.append(
            (
                draw(st.sampled_from(["x" * 100_000, "goal", "g\u00f6al", "done"])),
                Raw(draw(st.sampled_from(["true", " | ".join(f"s={i}" for i in range(20000)), "zz"]))),
            )
        )
    if not one_in(draw, 5):
        prog.rewards = []
        actions = sorted({c.action for c in prog.commands if c.action})
        for i in range(draw(st.integers(1, 3))):
            value = draw(
                st.sampled_from(
                    [Num(1), Dec("2.5"), Num(0), Num(10)] + ([Raw("-1"), Raw("p"), Raw("1/0")] if broken else [])
                )
            )
            action = f"a{i}" if one_in(draw, 6) or not actions else draw(st.sampled_from(actions))
            prog.rewards.append(
                draw(st.sampled_from([("action", action, value), ("state", Op("=", Name(names[0]), Num(i)), value)]))
            )
    return prog


# -- properties ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Prop:
    """A property with its meaning: ``kind`` P or R, ``opt`` max/min/None, ``bound`` (comparison,
    value) or None, ``path`` ("F", target) | ("U", phi, psi) | ("F<=", k, target) | ("X", target) |
    ("G", target); ``reward``: the reward structure named (None: the only one)."""

    text: str
    kind: str
    opt: str | None
    bound: tuple | None
    path: tuple
    reward: str | None = None

    @property
    def checked_opt(self) -> str | None:
        """The optimisation twinguard checks: a bound without min/max must hold for every scheduler."""
        if self.opt or self.bound is None:
            return self.opt
        return "min" if self.bound[0] in (">=", ">") else "max"


RAW_PROPERTIES = [
    'Pmax=? [F<=99999999999 "goal"]',
    'filter(max, Pmax=? [F "goal"], s=0)',
    'filter(avg, Pmin=? [G !"crash"])',
    'Pmax=? [F G "goal"]',
    'Pmax=? [F p>0.5]',
    'Pmax=? [F<=p "goal"]',
    'Pmax=? [F s=1/0]',
    'R{"nope"}min=? [F "goal"]',
    'multi(Pmax=? [F "goal"], Pmax=? [F "crash"])',
    'Pmax=? [ F ' + "(" * 3000 + '"goal"' + ")" * 3000 + ' ]',
    'Pmax=? [F "goal"',
    '',
    ';',
    'P<2 [F "goal"]',
    'Pmax>=0.5 [F "goal"]',
    'S=? ["goal"]',
    'Pmax=? [F<=-1 "goal"]',
    'Pmax=? [F[1,0] "goal"]',
    'R=? [C<=10]',
    'Pmax=? [F "goal"]; Pmin=? [F "crash"]',
    'Pmax=? [F>=1 "goal"]',
    'Pmax=? [F<=1e10 "goal"]',
]
TARGETS = [
    Label("goal"),
    Label("crash"),
    Label("done"),
    Label("nolabel"),
    Op("=", Name("s"), Num(1)),
    Op(">", Name("t"), Num(0)),
    Num(True),
    Not(Label("goal")),
]


@st.composite
def structured_properties(draw) -> Prop:
    target = draw(st.sampled_from(TARGETS))
    kind = draw(st.sampled_from(["P"] * 4 + ["R"]))
    opt = draw(st.sampled_from(["max", "min", None]))
    bound = None
    if one_in(draw, 4):
        bound = (
            draw(st.sampled_from([">=", ">", "<=", "<"])),
            draw(st.sampled_from([0.5, 0.0, 1.0, 0.3] if kind == "P" else [4.0, 0.0, 10.0, 2.5])),
        )
    if kind == "R":
        reward = draw(st.sampled_from(["cost", None]))
        path = ("F", target)
        head = "R" + (f'{{"{reward}"}}' if reward else "")
    else:
        reward = None
        form = draw(st.sampled_from(["F", "F", "U", "F<=", "X", "G"]))
        path = (
            ("U", Not(Label("crash")), target)
            if form == "U"
            else ("F<=", draw(st.sampled_from([0, 1, 2, 5])), target)
            if form == "F<="
            else (form, target)
        )
        head = "P"
    body = {
        "F": lambda: f"F {path[-1]}",
        "U": lambda: f"{path[1]} U {path[2]}",
        "F<=": lambda: f"F<={path[1]} {path[2]}",
        "X": lambda: f"X {path[1]}",
        "G": lambda: f"G {path[1]}",
    }
    op_text = opt or ""
    rel = f"{bound[0]}{bound[1]:g}" if bound else "=?"
    return Prop(f"{head}{op_text}{rel} [{body[path[0]]()}]", kind, opt, bound, path, reward)


properties = st.one_of(
    structured_properties(),
    structured_properties(),
    structured_properties(),
    st.sampled_from(RAW_PROPERTIES).map(Raw),
    st.text(max_size=30).map(Raw),
)


@st.composite
def prism_cases(draw) -> dict:
    prog = draw(prism_programs())
    text = prog.text()
    command = draw(st.sampled_from(["verify"] * 3 + ["inspect"]))
    opts, consts, params, props = [], {}, {}, []
    undefined = {name for _, name, value, _ in prog.consts if value is None}
    mode = "penalty"
    if command == "verify":
        if "p" in undefined or one_in(draw, 20):
            params["p"] = draw(st.sampled_from(['0.3', '0.3', '0.3', '0', '1', '0.5', '1e-300', '-0.1', 'nan']))
        if "N" in undefined or one_in(draw, 20):
            consts["N"] = draw(st.sampled_from(['3', '3', '2', '2', '-1', '99999999999', 'x']))
        props = draw(st.lists(properties, max_size=2))
        opts += [a for k, v in params.items() for a in ("--param", f"{k}={v}")]
        opts += [a for k, v in consts.items() for a in ("--const", f"{k}={v}")]
        opts += [a for p in props for a in ("--property", p.text if isinstance(p, Prop) else str(p))]
        if one_in(draw, 5):
            opts += ["--threshold", draw(st.sampled_from(["0.5", "0", "1", "0.99"]))]
        if one_in(draw, 6):
            mode = "constrained"
            opts += ["--mode", "constrained", "--threshold", draw(st.sampled_from(["0.5", "0.1", "0.9"]))]
        opts += ["--no-html", "--time-limit", "30", "--max-states", "50000"]
    else:
        opts += draw(st.sampled_from([[], ["--no-build"], ["--json"], ["--no-build", "--json"]]))
        if "N" in undefined and draw(st.booleans()):
            consts["N"] = "3"
            opts += ["--const", "N=3"]
        opts += ["--time-limit", "30", "--max-states", "50000"]
    return {
        "program": prog,
        "text": text,
        "command": command,
        "opts": opts,
        "consts": consts,
        "params": params,
        "props": props,
        "mode": mode,
        "how": draw(st.sampled_from(["clirunner", "fork"])),
    }
