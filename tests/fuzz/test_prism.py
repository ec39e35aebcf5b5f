"""Fuzzing PRISM files and properties (tests/fuzz/prism_cases.py) through `twinguard verify` and
`twinguard inspect`.

Besides the common rules, the independent reference (tests/fuzz/mdp_program.py and
mdp_reference.py, no Storm) decides what a program and its options mean: when it finds the input
invalid (a deadlock, an update out of range, a row that does not sum to one, an unknown label,
``P=?`` on an MDP, ...), twinguard must refuse it (exit 2); when twinguard answers, every value it
reports (max safety, min cost, each property) must hold the reference's value within its sound
bounds, each property's verdict must agree with the reference's value, the model's size must be
the reference's, and a constrained answer needs a model where every scheduler ends."""

from __future__ import annotations

import json
import math
import re
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import given

from tests.fuzz import mdp_reference as ref
from tests.fuzz.harness import (
    OTHER_CODES,
    VERIFY_CODES,
    assert_no_findings,
    campaign,
    fuzz_settings,
    invoke,
    judge,
    kind_of,
)
from tests.fuzz.mdp_program import Invalid, NoReference, Not, constants_env, explore, one_value_ranges
from tests.fuzz.outcomes import TALLY
from tests.fuzz.prism_cases import Prop, prism_cases

SURFACE = "prism"
TIME_LIMIT = 90.0
NOTES = "prism inputs by the reference's view"
CHECKED = "prism values checked against the reference"


def tol(value: float) -> float:
    """How far the reference's value may be from the exact one."""
    return 1e-9 * max(1.0, abs(value)) + 1e-12


def encloses(b: dict | None, value: float) -> bool:
    """Do the reported bounds hold ``value`` (infinite values must be reported infinite)?"""
    if b is None:
        return False
    v, lower, upper = (float(b[k]) for k in ("value", "lower", "upper"))  # JSON has "inf", "nan"
    if math.isinf(value):
        return v == value
    lower = -math.inf if math.isnan(lower) else lower
    return lower - tol(value) <= value <= upper + tol(value)


def prop_value(m, prop: Prop) -> float:
    """The reference's value of a structured property at the initial state (Invalid: twinguard
    must refuse it)."""
    opt = prop.checked_opt
    if opt is None:
        raise Invalid(f"{prop.text}: no min/max on an MDP")
    if prop.kind == "R":
        if not m.rewards or (prop.reward not in (None, "cost")):
            raise Invalid("no such reward structure")
        return ref.reach_reward(m, m.holds(prop.path[1]), opt)[0]
    form = prop.path[0]
    if form == "F":
        return ref.until(m, None, m.holds(prop.path[1]), opt)[0]
    if form == "U":
        return ref.until(m, m.holds(prop.path[1]), m.holds(prop.path[2]), opt)[0]
    if form == "F<=":
        return ref.bounded(m, None, m.holds(prop.path[2]), prop.path[1], opt)[0]
    if form == "X":
        return ref.next_step(m, m.holds(prop.path[1]), opt)[0]
    if form == "G":  # P[G phi] = 1 - P[F !phi], the optimisation turned round
        return 1.0 - ref.until(m, None, m.holds(Not(prop.path[1])), "min" if opt == "max" else "max")[0]
    raise AssertionError(form)


ZERO_WIDTH = "[bounds of width 0 that miss the reference]"


def missed(what: str, b: dict, value: float) -> str:
    """The problem of bounds ``b`` that do not hold the reference's ``value``; marked when the bounds
    have (next to) no width -- Storm's result had none (tests/fuzz/known.py)."""
    lo, hi = float(b["lower"]), float(b["upper"])
    flat = math.isfinite(value) and hi - lo <= 1e-12 * max(1.0, abs(hi))
    return f"{what}: reported {b['value']!r} in [{b['lower']!r}, {b['upper']!r}], the reference gives {value!r}" + (
        f" {ZERO_WIDTH}" if flat else ""
    )


SATISFIED = {">=": lambda a, b: a >= b, ">": lambda a, b: a > b, "<=": lambda a, b: a <= b, "<": lambda a, b: a < b}


class Expected:
    """What the reference says about one case: ``invalid`` (why twinguard must refuse) or the
    explored model with the values it must report; ``unknown``: the reference cannot say."""

    def __init__(self, case: dict):
        self.invalid = self.unknown = None
        self.model = None
        self.one_value: list[str] = []
        self.props: dict[str, float] = {}
        self.safety = None
        try:
            self._build(case)
        except Invalid as e:
            self.invalid = str(e)
        except NoReference as e:
            self.unknown = str(e)

    def _build(self, case: dict) -> None:
        prog = case["program"]
        params = case["params"]
        if case["command"] == "inspect":  # inspect builds with the parameters open
            params = {name: "1/7" for _, name, value, is_double in prog.consts if value is None and is_double}
            if any(
                value is None and not is_double and name not in case["consts"]
                for _, name, value, is_double in prog.consts
            ):
                raise NoReference("inspect without a value for an integer constant")
        env = constants_env(prog, case["consts"], params)
        self.one_value = one_value_ranges(prog, env)
        m = explore(prog, env)
        self.model = m
        if case["command"] == "inspect":
            return
        raw = [p for p in case["props"] if not isinstance(p, Prop)]
        labels = prog.label_names
        has_safety = {"goal", "crash"} <= labels and prog.rewards is not None
        if not has_safety and not case["props"]:
            raise Invalid("no goal/crash labels and cost reward, and no --property")
        for p in case["props"]:
            if isinstance(p, Prop):
                self.props[p.text] = prop_value(m, p)
        if raw:
            raise NoReference("a raw property")
        if has_safety:
            goal, crash = m.labels["goal"], m.labels["crash"]
            done = m.labels.get("done", goal | crash)
            everything = set(range(len(m.states)))
            self.safety = {
                "max_safety": ref.until(m, everything - crash, goal, "max")[0],
                "min_cost": ref.reach_reward(m, done, "min")[0],
                "stopping": 0 in ref.prob1_all(m, everything - (goal | crash), goal | crash),
            }


ONE_VALUE = "[the program assigns a variable with a one-value range]"


def reference_problems(case: dict, run, out: Path) -> list[str]:
    exp = Expected(case)
    found = _disagreements(exp, case, run, out)
    return [f"{p} {ONE_VALUE}" for p in found] if found and exp.one_value else found


def _disagreements(exp: Expected, case: dict, run, out: Path) -> list[str]:
    what = ("invalid" if exp.invalid else "no reference" if exp.unknown else "valid") + f", exit {run.code}"
    TALLY.note(NOTES, what + (f": {kind_of(run)}" if run.code == 2 and not exp.invalid and not exp.unknown else ""))
    if run.code is None or run.code < 0 or run.code == 4:
        return []
    if exp.invalid:
        if case["command"] == "verify" or (case["command"] == "inspect" and "--no-build" not in case["opts"]):
            if run.code != 2:
                return [
                    f"the reference finds the input invalid ({exp.invalid}) but twinguard answered (exit {run.code})"
                ]
        return []
    if exp.model is None or run.code == 2:
        return []
    if case["command"] == "inspect":
        return size_problems(exp.model, run) if "--no-build" not in case["opts"] else []
    try:
        report = json.loads((out / "report.json").read_text())
    except (OSError, ValueError) as e:
        return [f"exit {run.code} but no readable report.json ({e})"]
    found = (
        [f"{report['model']['states']} states; the reference explores {len(exp.model.states)}"]
        if report["model"]["states"] != len(exp.model.states)
        else []
    )
    for p in report.get("properties") or []:
        if p["property"] not in exp.props:
            continue
        v = exp.props[p["property"]]
        TALLY.note(CHECKED, p["property"].split("[")[0] + ("" if math.isfinite(v) else " (infinite)"))
        if not encloses(p, v):
            found.append(missed(p["property"], p, v))
        if p["comparison"] and p["verdict"] in ("holds", "violated"):
            sat, clear = SATISFIED[p["comparison"]](v, p["bound"]), abs(v - p["bound"]) > tol(v)
            if p["verdict"] == "holds" and not sat and clear:
                found.append(f"{p['property']} holds, but the reference's value is {v!r}")
            if p["verdict"] == "violated" and sat and clear:
                found.append(f"{p['property']} violated, but the reference's value is {v!r}")
    results = report.get("results")
    if exp.safety is not None and results:
        for key in ("max_safety", "min_cost"):
            TALLY.note(CHECKED, key + ("" if math.isfinite(exp.safety[key]) else " (infinite)"))
            if not encloses(results[key], exp.safety[key]):
                found.append(missed(key, results[key], exp.safety[key]))
        if results["stopping"] != exp.safety["stopping"]:
            found.append(f"stopping {results['stopping']}, the reference says {exp.safety['stopping']}")
        s = results["scheduler_safety"]
        if s["lower"] > exp.safety["max_safety"] + tol(exp.safety["max_safety"]):
            found.append(
                f"the min-cost scheduler's safety {s} is above the reference's max safety {exp.safety['max_safety']!r}"
            )
    if case["mode"] == "constrained" and report.get("constrained") and exp.safety and not exp.safety["stopping"]:
        found.append("a constrained answer on a model where some scheduler never ends")
    return found


_SIZE = re.compile(r"(\d+) states, (\d+) transitions, (\d+) choices")


def size_problems(m, run) -> list[str]:
    """inspect's built size against the reference's exploration."""
    if run.stdout.lstrip().startswith("{"):
        size = json.loads(run.stdout).get("size")
        got = size and (size["states"], size["transitions"], size["choices"])
    else:
        hit = _SIZE.search(run.stdout)
        got = hit and tuple(int(g) for g in hit.groups())
    if not got:
        return []
    TALLY.note(CHECKED, "inspect size")
    # (Storm's parametric build keeps two branches to the same successor as two entries)
    if got[0] == len(m.states) and got[2] == m.nr_choices and got[1] in (m.transitions, m.branches):
        return []
    want = (len(m.states), f"{m.transitions} or {m.branches}", m.nr_choices)
    return [f"inspect: (states, transitions, choices) {tuple(got)}, the reference {want}"]


def run_case(case: dict, root: Path, *, collect: bool) -> None:
    work = Path(tempfile.mkdtemp(dir=root))
    try:
        path = work / "model.prism"
        path.write_text(case["text"], encoding="utf-8")
        args = [case["command"], path, *case["opts"]]
        if case["command"] == "verify":
            args += ["--out", work / "out"]
        run = invoke(args, how=case["how"], timeout=TIME_LIMIT)
        codes = VERIFY_CODES if case["command"] == "verify" else OTHER_CODES
        extra = reference_problems(case, run, work / "out")
        judge(
            SURFACE,
            run,
            codes,
            time_limit=TIME_LIMIT,
            extra=extra,
            collect=collect,
            reproducer={"files": {"model.prism": path}, "options": case["opts"]},
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)


@fuzz_settings(30)
@given(case=prism_cases())
def test_random_prism_programs_end_in_a_documented_exit_code(case, fuzz_root):
    run_case(case, fuzz_root, collect=False)


@pytest.mark.fuzz
def test_campaign_prism(fuzz_root):
    @campaign(3000)
    @given(case=prism_cases())
    def one(case):
        run_case(case, fuzz_root, collect=True)

    one()
    assert_no_findings(SURFACE)
