"""Fuzzing scenario files: valid scenarios with fields deleted, retyped, set to extreme numbers,
huge or odd strings, unknown keys and sections, and broken TOML syntax, through `twinguard verify`
(and sometimes `generate`). Every file ends in a documented exit code with a one-line message."""

from __future__ import annotations

import json
import math
import re
import shutil
import tempfile
import tomllib
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.fuzz.harness import OTHER_CODES, VERIFY_CODES, assert_no_findings, campaign, fuzz_settings, invoke, judge
from tests.fuzz.outcomes import TALLY
from tests.support import collision_reference, collision_toml, scenario_toml, uav_reference
from twinguard.generator import parse_scenario
from twinguard.verifier.core.errors import ScenarioError

ROOT = Path(__file__).resolve().parents[2]
SURFACE = "scenario"
BASES = [
    scenario_toml(),
    scenario_toml(
        width=4,
        height=2,
        targets=((3, 1), (0, 1)),
        no_fly=((1, 0),),
        failure_level=4,
        true_gen=0.05,
        true_agg=0.2,
        estimator="worst",
    ),
    scenario_toml(
        width=2,
        height=2,
        targets=((1, 1),),
        failure_level=2,
        estimator="map",
        extra='\n[monitor]\nsteps = 5\nseed = 3\nmode = "constrained"\n',
    ),
    collision_toml(bands=3, horizon=2),
    collision_toml(bands=4, horizon=3, allow_aggressive=False, costs={"g_flat": 2}),
    (ROOT / "models" / "collision_avoidance.toml").read_text(),
    (ROOT / "models" / "uav_delivery.toml").read_text(),
]
TIME_LIMIT = 90.0  # seconds for one command (Storm itself has --time-limit 30)

# -- values ------------------------------------------------------------------------------------


class Literal(str):
    """TOML text written as it is: values a Python number or string cannot stand for."""


LITERALS = [
    Literal(t)
    for t in (
        "1" * 5000,
        "0x7fffffffffffffff",
        "0o777",
        "0b101",
        "1_000",
        "+inf",
        "-nan",
        "1979-05-27T07:32:00Z",
        "1979-05-27",
        "07:32:00",
        "1e+400",
        "-0",
        "'raw'",
    )
]
EXTREMES = LITERALS + [
    1e308,
    -1e308,
    1.7976931348623157e308,
    5e-324,
    -0.0,
    0,
    -1,
    1,
    2,
    0.5,
    1.0000000001,
    2**63,
    -(2**63),
    2**63 - 1,
    2**64,
    10**400,
    math.inf,
    -math.inf,
    math.nan,
    "nan",
    "inf",
    "-1",
    "1e308",
    "2**63",
    "0x10",
    "",
    " ",
    1e-320,
    100000,
    10**9,
]
odd_text = st.one_of(
    st.text(max_size=40),
    st.sampled_from(
        [
            "\u202e\u0645\u0631\u062d\u0628\u0627",
            "\U0001f6e9\ufe0f",
            "a\x00b",
            "\x7f",
            "e\u0301",
            "\ufeff",
            "line\nbreak",
            "tab\there",
            "$(reboot)",
            "{{ 7*7 }}",
            "{% raw %}",
            "\\",
            "'\"",
            "..",
            "../x",
            "q_gen",
            "gentle",
            "uav_delivery",
            "collision_avoidance",
        ]
    ),
    st.builds(
        lambda s, n: s * n, st.sampled_from(["x", "\u00e9", "\U0001f600", "ab\n"]), st.sampled_from([1000, 100_000])
    ),
)
scalars = st.one_of(st.sampled_from(EXTREMES), st.integers(-10, 12), st.floats(allow_nan=True), st.booleans(), odd_text)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(min_size=1, max_size=8), inner, max_size=3)
    ),
    max_leaves=8,
)
KNOWN_KEYS = [
    "name",
    "model",
    "width",
    "height",
    "start",
    "targets",
    "no_fly",
    "initial",
    "failure_level",
    "parameter",
    "cost",
    "prior",
    "alpha",
    "beta",
    "mode",
    "true",
    "estimator",
    "threshold",
    "epsilon",
    "steps",
    "seed",
    "sensing",
    "bands",
    "own_initial",
    "time_to_encounter",
    "allow_aggressive",
    "down",
    "stay",
    "up",
    "description",
    "sigma",
]
KNOWN_SECTIONS = [
    "scenario",
    "grid",
    "damage",
    "manoeuvres",
    "failure",
    "parameters",
    "verify",
    "monitor",
    "sensors",
    "encounter",
    "intruder",
    "manoeuvres.wild",
    "parameters.q_new",
    "parameters.q_gen.prior",
]
keys = st.one_of(st.sampled_from(KNOWN_KEYS), st.text(min_size=1, max_size=12))


# -- writing TOML back ---------------------------------------------------------------------------


def toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else toml_string(k)


def toml_string(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_value(v) -> str:
    if isinstance(v, Literal):
        return str(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return toml_string(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


def dump_toml(doc: dict) -> str:
    """A TOML text of ``doc``: tables as [sections], a table's table as [a.b], deeper ones inline."""
    lines = [f"{toml_key(k)} = {toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]

    def table(path, d, depth):
        lines.append(f"\n[{'.'.join(toml_key(p) for p in path)}]")
        subs = []
        for k, v in d.items():
            if isinstance(v, dict) and depth < 2 and v:
                subs.append((k, v))
            else:
                lines.append(f"{toml_key(k)} = {toml_value(v)}")
        for k, v in subs:
            table(path + [k], v, depth + 1)

    for k, v in doc.items():
        if isinstance(v, dict):
            table([k], v, 1)
    return "\n".join(lines) + "\n"


# -- mutations -----------------------------------------------------------------------------------


def slots(node, path=()):
    """Every (container, key) of the document, tables and leaves, list items included."""
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for k, v in list(items):
        yield node, k
        if isinstance(v, (dict, list)):
            yield from slots(v, path + (k,))


def mutate_doc(draw, doc: dict) -> None:
    places = list(slots(doc))
    op = draw(
        st.sampled_from(
            [
                "delete",
                "retype",
                "extreme",
                "string",
                "unknown_key",
                "unknown_section",
                "swap",
                "list",
                "extreme",
                "delete",
            ]
        )
    )
    if op == "unknown_section" or not places:
        section = draw(st.one_of(st.sampled_from(KNOWN_SECTIONS), st.text(min_size=1, max_size=10)))
        target = doc
        for part in section.split(".")[:-1]:
            target = target.setdefault(part, {}) if isinstance(target.get(part, {}), dict) else {}
        target[section.split(".")[-1]] = draw(st.dictionaries(keys, values, max_size=3))
        return
    node, k = draw(st.sampled_from(places))
    if op == "delete":
        del node[k]
    elif op == "retype":
        node[k] = draw(values)
    elif op == "extreme":
        node[k] = draw(st.sampled_from(EXTREMES))
    elif op == "string":
        node[k] = draw(odd_text)
    elif op == "unknown_key":
        target = node[k] if isinstance(node[k], dict) else node if isinstance(node, dict) else doc
        target[draw(keys)] = draw(values)
    elif op == "swap":
        other, j = draw(st.sampled_from(places))
        try:
            node[k], other[j] = other[j], node[k]
        except (KeyError, IndexError):  # one held the other and is gone
            pass
    elif op == "list" and isinstance(node[k], list):
        lst = node[k]
        how = draw(st.sampled_from(["append", "pop", "nest", "empty", "duplicate", "long"]))
        if how == "append":
            lst.append(draw(values))
        elif how == "pop" and lst:
            lst.pop(draw(st.integers(0, len(lst) - 1)))
        elif how == "nest":
            node[k] = [lst]
        elif how == "empty":
            node[k] = []
        elif how == "duplicate":
            node[k] = lst + lst
        elif how == "long":
            node[k] = [lst[0] if lst else 0] * draw(st.sampled_from([100, 10_000]))
    else:
        node[k] = draw(values)


def mutate_text(draw, data: bytes) -> bytes:
    op = draw(
        st.sampled_from(
            ["delete", "insert", "duplicate_line", "truncate", "bytes", "bom", "crlf", "nul", "duplicate_section"]
        )
    )
    pos = draw(st.integers(0, max(0, len(data) - 1)))
    if op == "delete":
        return data[:pos] + data[pos + 1 :]
    if op == "insert":
        return (
            data[:pos]
            + draw(
                st.sampled_from(
                    [
                        b"[",
                        b"]",
                        b"{",
                        b"}",
                        b"=",
                        b'"',
                        b"'",
                        b"#",
                        b"\n",
                        b",",
                        b".",
                        b"\\",
                        b"[[",
                        b"= =",
                        b'"""',
                        b"\t",
                    ]
                )
            )
            + data[pos:]
        )
    if op == "duplicate_line":
        lines = data.split(b"\n")
        i = draw(st.integers(0, len(lines) - 1))
        return b"\n".join(lines[: i + 1] + lines[i:])
    if op == "duplicate_section":
        heads = [m.start() for m in re.finditer(rb"^\[", data, re.M)]
        if len(heads) < 2:
            return data + data
        i = draw(st.integers(0, len(heads) - 2))
        return data + b"\n" + data[heads[i] : heads[i + 1]]
    if op == "truncate":
        return data[:pos]
    if op == "bytes":
        return (
            data[:pos]
            + draw(st.sampled_from([b"\xff", b"\xc3", b"\xed\xa0\x80", b"\xfe\xff", b"\x80abc"]))
            + data[pos:]
        )
    if op == "bom":
        return b"\xef\xbb\xbf" + data
    if op == "crlf":
        return data.replace(b"\n", b"\r\n")
    return data[:pos] + b"\x00" + data[pos:]


@st.composite
def scenario_files(draw) -> bytes:
    """The bytes of a scenario file: a valid one, mutated."""
    doc = tomllib.loads(draw(st.sampled_from(BASES)))
    for _ in range(draw(st.integers(0, 3))):
        mutate_doc(draw, doc)
    data = dump_toml(doc).encode("utf-8")
    if draw(st.integers(0, 3)) == 0:
        data = mutate_text(draw, data)
    return data


@st.composite
def scenario_cases(draw) -> dict:
    return {
        "data": draw(scenario_files()),
        "command": draw(st.sampled_from(["verify"] * 5 + ["generate"])),
        "max_states": draw(st.sampled_from([20000, 200000])),
        "how": draw(st.sampled_from(["clirunner", "fork"])),
    }


# -- one input --------------------------------------------------------------------------------------


def verdict_problems(out: Path, code: int, data: bytes) -> list[str]:
    """A verdict must agree with its exit code, with the one rule on sound bounds and with the
    independent reference solvers of tests/support.py (built from the scenario's description, not
    from the PRISM file): the reported bounds of max safety and min cost hold their values."""
    try:
        report = json.loads((out / "report.json").read_text())
    except (OSError, ValueError) as e:
        return [f"exit {code} but no readable report.json ({e})"]
    codes = {"holds": 0, "computed": 0, "violated": 1, "inconclusive": 3, "error": 4}
    if codes.get(report["verdict"]) != code:
        return [f"verdict {report['verdict']!r} with exit code {code}"]
    s, p = (report.get("results") or {}).get("scheduler_safety"), report.get("threshold")
    if (
        s
        and p is not None
        and report["certificate"]["ok"]
        and not report.get("properties")
        and not report.get("constrained")
        and not report.get("robust")
    ):
        rule = "holds" if s["lower"] >= p else "violated" if s["upper"] < p else "inconclusive"
        if rule != report["verdict"]:
            return [
                f"verdict {report['verdict']!r} but the bounds [{s['lower']}, {s['upper']}] against {p} give {rule!r}"
            ]
    return reference_problems(report, data)


def reference_problems(report: dict, data: bytes) -> list[str]:
    results = report.get("results")
    q = {name: e["value"] for name, e in (report.get("estimates") or {}).items()}
    if not results or report.get("from_state"):
        return []
    try:
        scenario = parse_scenario(data.decode("utf-8"), "scenario.toml")
    except (ScenarioError, UnicodeDecodeError) as e:
        return [f"verify answered on a scenario the generator refuses: {e}"]
    if scenario.state_dependent or any(m.parameter not in q for m in scenario.manoeuvres):
        return []
    model, ctx, levels = scenario.model, scenario.spec.get("context", {}), scenario.damage.failure_level**2
    if model == "uav_delivery" and ctx["width"] * ctx["height"] * len(ctx["targets"]) * levels <= 20_000:
        ref = uav_reference(scenario, q)
    elif model == "collision_avoidance" and ctx["bands"] ** 2 * ctx["horizon"] * levels <= 200_000:
        ref = collision_reference(scenario, q)
    else:
        return []
    found = []
    for key, value, tol in (("max_safety", ref["max_safety"], 1e-9), ("min_cost", ref["min_cost"], 1e-7)):
        b = results[key]
        TALLY.note("scenario values checked against the reference", key)
        slack = tol * max(1.0, abs(value))
        if not float(b["lower"]) - slack <= value <= float(b["upper"]) + slack:
            found.append(
                f"{key}: reported {b['value']!r} in [{b['lower']!r}, {b['upper']!r}], the reference "
                f"(tests/support.py) gives {value!r}"
            )
    return found


def run_case(case: dict, root: Path, *, collect: bool) -> None:
    work = Path(tempfile.mkdtemp(dir=root))
    try:
        path = work / "scenario.toml"
        path.write_bytes(case["data"])
        if case["command"] == "generate":
            args, codes = ["generate", path, "-o", work / "gen"], OTHER_CODES
        else:
            args = [
                "verify",
                path,
                "--no-html",
                "--max-states",
                case["max_states"],
                "--time-limit",
                30,
                "--out",
                work / "out",
            ]
            codes = VERIFY_CODES
        run = invoke(args, how=case["how"], timeout=TIME_LIMIT)
        extra = (
            verdict_problems(work / "out", run.code, case["data"])
            if case["command"] == "verify" and run.code in (0, 1, 3)
            else []
        )
        judge(
            SURFACE,
            run,
            codes,
            time_limit=TIME_LIMIT,
            extra=extra,
            collect=collect,
            reproducer={"files": {"scenario.toml": path}},
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)


@fuzz_settings(30)
@given(case=scenario_cases())
def test_mutated_scenarios_end_in_a_documented_exit_code(case, fuzz_root):
    run_case(case, fuzz_root, collect=False)


@pytest.mark.fuzz
def test_campaign_scenarios(fuzz_root):
    @campaign(4000)
    @given(case=scenario_cases())
    def one(case):
        run_case(case, fuzz_root, collect=True)

    one()
    assert_no_findings(SURFACE)
