"""Fuzzing the answers to user properties on models with several initial states and with nested
operators (tests/fuzz/answer_cases.py), judged by Storm's exact engine (rational arithmetic).

Besides the common rules of every run: each property's sound bounds hold the exact value at every
initial state (``initial_states`` of report.json, or the property itself with one), a per-state
verdict agrees with the exact value, and the property's verdict follows the rule over all initial
states -- holds only if every initial state satisfies it, violated only if one does not. A refusal
(exit 2) is counted, not judged."""

from __future__ import annotations

import json
import math
import shutil
import tempfile
from fractions import Fraction
from pathlib import Path

import pytest
import stormpy
from hypothesis import given

from tests.fuzz.answer_cases import answer_cases
from tests.fuzz.harness import VERIFY_CODES, assert_no_findings, campaign, fuzz_settings, invoke, judge, kind_of
from tests.fuzz.outcomes import TALLY
from twinguard.verifier.storm import _nested

SURFACE = "answers"
TIME_LIMIT = 90.0
CHECKED = "answers checked against Storm's exact engine"
SATISFIED = {">=": lambda a, b: a >= b, ">": lambda a, b: a > b, "<=": lambda a, b: a <= b, "<": lambda a, b: a < b}


def _number(x) -> Fraction | float:
    """A reported or exact number as an exact one (infinity kept)."""
    v = float(x)
    return v if math.isinf(v) or math.isnan(v) else Fraction(v)


def exact_values(path: Path, text: str) -> dict[int, Fraction | float]:
    """Storm's exact engine: the checked formula at each initial state, keyed by its value of s."""
    prog = stormpy.parse_prism_program(str(path))
    prop = stormpy.parse_properties(text, prog)[0]
    model = stormpy.build_model[stormpy.Rational](prog, options=stormpy.BuilderOptions([prop, prop], build_full=True))
    r = stormpy.model_checking(model, prop, environment=stormpy.environments.exact(), only_initial_states=False)
    out = {}
    for s in model.initial_states:
        value = str(r.get_value(s))
        out[json.loads(str(model.state_valuations.to_json(s)))["s"]] = math.inf if value == "inf" else Fraction(value)
    return out


def encloses(entry: dict, v) -> bool:
    lo, hi, value = (_number(entry[k]) for k in ("lower", "upper", "value"))
    if v == math.inf:
        return value == math.inf
    return lo <= v <= hi


def answer_problems(case: dict, run, out: Path, model: Path) -> list[str]:
    if run.code not in (0, 1, 3):
        TALLY.note("answers by outcome", kind_of(run))
        return []
    report = json.loads((out / "report.json").read_text())
    found = []
    for p in report["properties"]:
        want = exact_values(model, p["checked"])
        nested = _nested.is_nested(p["checked"])  # (its text, as Storm prints it)
        TALLY.note(CHECKED, ("nested" if nested else "flat") + (", several initial states" if len(want) > 1 else ""))
        per_state = p.get("initial_states") or [{"state": {"s": next(iter(want))}, **p}]
        got = {e["state"]["s"]: e for e in per_state}
        if set(got) != set(want):
            found.append(f"{p['property']}: reported initial states {sorted(got)}, Storm's are {sorted(want)}")
            continue
        if len(want) > 1 and "initial_states" not in p:
            found.append(f"{p['property']}: {len(want)} initial states but no initial_states in the report")
        sat = {}
        for s, v in want.items():
            e = got[s]
            if not encloses(e, v):
                found.append(f"{p['property']} at s={s}: [{e['lower']!r}, {e['upper']!r}] misses the exact value {v}")
            if p["comparison"]:
                sat[s] = SATISFIED[p["comparison"]](v, Fraction(p["bound"]))
                if e["verdict"] == "holds" and not sat[s] or e["verdict"] == "violated" and sat[s]:
                    found.append(f"{p['property']} at s={s}: {e['verdict']}, but the exact value is {v}")
        if p["verdict"] == "holds" and not all(sat.values()):
            found.append(f"{p['property']} holds, but not in every initial state ({sat})")
        if p["verdict"] == "violated" and all(sat.values()):
            found.append(f"{p['property']} violated, but every initial state satisfies it ({sat})")
    return found


def run_case(case: dict, root: Path, *, collect: bool) -> None:
    work = Path(tempfile.mkdtemp(dir=root))
    saved = _nested.EXACT_MAX_STATES
    try:
        if not case["exact"]:
            _nested.EXACT_MAX_STATES = 0  # the forked or in-process command sees it
        path = work / "model.prism"
        path.write_text(case["text"], encoding="utf-8")
        opts = [a for p in case["props"] for a in ("--property", p)]
        opts += ["--no-html", "--time-limit", "60", "--out", work / "out"]
        run = invoke(["verify", path, *opts], how=case["how"], timeout=TIME_LIMIT)
        extra = answer_problems(case, run, work / "out", path)
        judge(
            SURFACE,
            run,
            VERIFY_CODES,
            time_limit=TIME_LIMIT,
            extra=extra,
            collect=collect,
            reproducer={"files": {"model.prism": path}, "options": [str(o) for o in opts[:-1]]},
        )
    finally:
        _nested.EXACT_MAX_STATES = saved
        shutil.rmtree(work, ignore_errors=True)


@fuzz_settings(15)
@given(case=answer_cases())
def test_several_initial_states_and_nested_operators_are_answered_soundly(case, fuzz_root):
    run_case(case, fuzz_root, collect=False)


@pytest.mark.fuzz
def test_campaign_answers(fuzz_root):
    @campaign(1500)
    @given(case=answer_cases())
    def one(case):
        run_case(case, fuzz_root, collect=True)

    one()
    assert_no_findings(SURFACE)
