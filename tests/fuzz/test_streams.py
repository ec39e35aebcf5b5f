"""Fuzzing observation streams of `twinguard monitor --observations FILE`: the transitions of real
missions of the tiny scenario, with lines replaced, inserted, removed, repeated or cut off: wrong
actions, states and types, missing and extra keys, a key given twice, non-JSON, 100000-deep
nesting, non-UTF-8 bytes, empty lines, huge strings, lines longer than a line may be.

Besides the common rules: an error names FILE:LINE, no earlier than the first changed line, and
every observation before it stays in the log; a line that names a key twice or is too long is
refused (no later line is named); a stream that ends early pauses (exit 0); a
finished mission's exit code follows its summary; and a stream that is fixed (or completed) after
an error (or a pause) resumes to the very log of the uninterrupted stream."""

from __future__ import annotations

import json
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.fuzz.conftest import BASE_SEEDS
from tests.fuzz.harness import MISSION_CODES, assert_no_findings, campaign, fuzz_settings, invoke, judge, mission_code
from twinguard.verifier.core.errors import LogError
from twinguard.verifier.core.missionlog import read_log, strip_volatile
from twinguard.verifier.core.options import MAX_OBSERVATION_LINE

SURFACE = "stream"
TIME_LIMIT = 60.0
ACTIONS = [f"{m}_{d}" for m in ("gentle", "aggressive") for d in ("north", "south", "east", "west")]
DEEP = b"[" * 100_000 + b"]" * 100_000


def line(obj) -> bytes:
    return json.dumps(obj).encode()


@st.composite
def bad_lines(draw, valid: dict) -> bytes:
    """One line that is wrong in one way (or, now and then, still right)."""
    nxt = dict(valid["next"])
    kind = draw(
        st.sampled_from(
            [
                "action",
                "state",
                "types",
                "missing",
                "extra",
                "json",
                "deep",
                "utf8",
                "empty",
                "huge",
                "giant",
                "duplicate",
                "value",
                "valid_variant",
            ]
        )
    )
    if kind == "action":
        return line(
            {
                "action": draw(
                    st.sampled_from(
                        ACTIONS + ["stop", "wear", "", "GENTLE_EAST", "gentle_east "] + [draw(st.text(max_size=10))]
                    )
                ),
                "next": nxt,
            }
        )
    if kind == "state":
        var = draw(st.sampled_from(sorted(nxt)))
        nxt[var] = draw(st.sampled_from([nxt[var] + 1, nxt[var] - 1, -1, 99, 2**63, -(2**63), 10**30, 0]))
        return line({"action": valid["action"], "next": nxt})
    if kind == "types":
        field = draw(st.sampled_from(["action", "next", "var"]))
        odd = draw(st.sampled_from([None, 1, 1.5, True, [], {}, "1", [1, 2], {"x": None}]))
        if field == "var":
            nxt[draw(st.sampled_from(sorted(nxt)))] = draw(
                st.sampled_from([1.0, "1", True, None, [1], 1e400, {"a": 1}])
            )
            return line({"action": valid["action"], "next": nxt})
        return line({**valid, field: odd})
    if kind == "missing":
        what = draw(st.sampled_from(["action", "next", "var", "all"]))
        if what == "var":
            nxt.pop(draw(st.sampled_from([k for k in sorted(nxt) if k != "pending"])))
            return line({"action": valid["action"], "next": nxt})
        return line({} if what == "all" else {k: v for k, v in valid.items() if k != what})
    if kind == "extra":
        extra = draw(
            st.sampled_from(
                [
                    {"foo": 1},
                    {"t": -1},
                    {"t": 10**6},
                    {"t": "1"},
                    {"state": {"x": 5}},
                    {"state": {}},
                    {"state": nxt},
                    {"Action": "x"},
                ]
            )
        )
        if draw(st.booleans()):
            nxt[draw(st.sampled_from(["w", "pending", "X"]))] = 0
        return line({"action": valid["action"], "next": nxt, **extra})
    if kind == "json":
        return draw(
            st.sampled_from(
                [
                    b"{",
                    b"nope",
                    b"{'action': 'gentle_east'}",
                    b"NaN",
                    b"[1,2",
                    b"null",
                    b"1",
                    b'"action"',
                    b"[]",
                    b"true",
                    b'{"action": "gentle_east", "next": {"x": 1,}}',
                    b'{"action":"gentle_east","next":{"x":' + b"1" * 5000 + b"}}",
                    b'{"action":"gentle_east","next":{"x":1e400}}',
                    b"\x00",
                    b"{}{}",
                ]
            )
        )
    if kind == "deep":
        return draw(
            st.sampled_from(
                [DEEP, b'{"action": "gentle_east", "next": ' + DEEP + b"}", b'{"a":' * 50_000 + b"1" + b"}" * 50_000]
            )
        )
    if kind == "utf8":
        return draw(
            st.sampled_from(
                [b"\xff\xfe", line(valid)[:-2] + b"\xc3" + b"}}", b'{"action": "\xed\xa0\x80"}', b"\x80" + line(valid)]
            )
        )
    if kind == "empty":
        return draw(st.sampled_from([b"", b"   ", b"\t", b"\r"]))
    if kind == "huge":
        big = draw(st.sampled_from(["x" * 100_000, "\U0001f6e9" * 30_000, "a\nb" * 10_000]))
        return line(
            draw(
                st.sampled_from(
                    [{"action": big, "next": nxt}, {"action": valid["action"], "next": {big: 1}}, {**valid, "foo": big}]
                )
            )
        )
    if kind == "giant":  # longer than a line may be: refused after its first MiB, never read whole
        pad = b"x" * (MAX_OBSERVATION_LINE + draw(st.sampled_from([-20, 1, 100])))
        return draw(st.sampled_from([b'{"action": "' + pad + b'"}', line(valid)[:-1] + b', "t": "' + pad + b'"}']))
    if kind == "duplicate":  # one key twice: the last one would win under a plain JSON reader
        return duplicated(draw, valid)
    if kind == "value":
        return line(draw(st.sampled_from([1, "gentle_east", None, [valid], {"action": valid["action"]}])))
    # still right: the same transition written differently
    return draw(
        st.sampled_from(
            [
                line(valid) + b"\r",
                b"  " + line(valid),
                json.dumps(valid, indent=None, separators=(",", ":")).encode(),
                line({"next": nxt, "action": valid["action"]}),
            ]
        )
    )


def duplicated(draw, valid: dict) -> bytes:
    """``valid`` with one key written twice: "action", "next", "state" or a variable of "next",
    the forged value first or last, the same or another value."""
    nxt = dict(valid["next"])
    where = draw(st.sampled_from(["action", "next", "state", "variable"]))
    forged_first = draw(st.booleans())

    def pairs(obj: dict, key: str, forged) -> str:
        items = [f"{json.dumps(k)}: {json.dumps(v)}" for k, v in obj.items()]
        extra = f"{json.dumps(key)}: {json.dumps(forged)}"
        i = list(obj).index(key) + (0 if forged_first else 1)
        items.insert(i, extra)
        return "{" + ", ".join(items) + "}"

    if where == "variable":
        var = draw(st.sampled_from(sorted(nxt)))
        inner = pairs(nxt, var, draw(st.sampled_from([nxt[var], nxt[var] + 1, 0])))
        return f'{{"action": {json.dumps(valid["action"])}, "next": {inner}}}'.encode()
    obj = {"action": valid["action"], "next": nxt}
    if where == "state":
        obj["state"] = nxt
    forged = {
        "action": draw(st.sampled_from([valid["action"], *ACTIONS])),
        "next": {**nxt, "x": nxt.get("x", 0) + 1},
        "state": {},
    }[where]
    return pairs(obj, where, forged).encode()


def refused_lines(lines: list[bytes]) -> int | None:
    """The first line (1-based) the monitor must stop at whatever came before it: one that names a
    key twice or is longer than a line may be (an independent check: json's own pairs counted)."""

    def hook(pairs):
        if len({k for k, _ in pairs}) != len(pairs):
            raise KeyError("repeated")
        return dict(pairs)

    for n, raw in enumerate(lines, 1):
        if len(raw) > MAX_OBSERVATION_LINE:
            return n
        try:
            json.loads(raw.decode("utf-8"), object_pairs_hook=hook)
        except KeyError:
            return n
        except (ValueError, RecursionError):
            continue
    return None


@st.composite
def stream_cases(draw, how=("fork",) * 19 + ("subprocess",)) -> dict:
    seed = draw(st.sampled_from(list(BASE_SEEDS)))
    return {
        "seed": seed,
        "ops": draw(
            st.lists(
                st.tuples(
                    st.sampled_from(
                        ["replace", "insert", "delete", "duplicate", "swap", "cut", "extend", "append_bad"]
                    ),
                    st.integers(0, 10**6),
                    st.randoms(use_true_random=False),
                ),
                min_size=1,
                max_size=3,
            )
        ),
        "newline_at_end": draw(st.sampled_from([True, True, False])),
        "draw": draw(st.data()),
        "how": draw(st.sampled_from(how)),
    }


def mutated_stream(case: dict, valid: list[dict]) -> tuple[list[bytes], int]:
    """The stream's lines and the index (1-based) of its first changed line."""
    lines = [line(v) for v in valid]
    original = list(lines)
    for op, pos, rnd in case["ops"]:
        i = pos % (len(lines) + 1)
        model = valid[min(i, len(valid) - 1)]
        if op in ("replace", "insert"):
            bad = case["draw"].draw(bad_lines(model))
            lines[i : i + (op == "replace")] = [bad]
        elif op == "delete" and lines:
            del lines[i % len(lines)]
        elif op == "duplicate" and lines:
            j = i % len(lines)
            lines.insert(j, lines[j])
        elif op == "swap" and len(lines) > 1:
            j, k = rnd.sample(range(len(lines)), 2)
            lines[j], lines[k] = lines[k], lines[j]
        elif op == "cut":
            lines = lines[:i]
        elif op == "extend":
            lines += [line(rnd.choice(valid)) for _ in range(rnd.randint(1, 3))]
        elif op == "append_bad":
            lines.append(case["draw"].draw(bad_lines(model)))
    first = next((n for n, (a, b) in enumerate(zip(lines, original), 1) if a != b), min(len(lines), len(original)) + 1)
    return lines, first


def logged(log: Path) -> tuple[list[dict], list[dict], dict | None]:
    header, steps, summary, _ = read_log(log, repair=False)
    return header, steps, summary


def comparable(log: Path) -> list:
    """The log's records for comparing runs: without wall-clock fields, the chain and the stream's path."""
    header, steps, summary = logged(log)
    header = strip_volatile(header)
    header["settings"].pop("observations", None)
    return [header, *strip_volatile(steps), strip_volatile(summary)]


@dataclass
class Context:
    flown: dict  # seed -> the mission flown (conftest.Flown)
    tiny: Path  # the scenario
    root: Path  # scratch space
    refs: dict  # seed -> (comparable log, exit code) of the unchanged stream


def run_case(case: dict, ctx: Context, *, collect: bool) -> None:
    valid = ctx.flown[case["seed"]].observations()
    lines, first = mutated_stream(case, valid)
    work = Path(tempfile.mkdtemp(dir=ctx.root))
    try:
        obs = work / "obs.jsonl"
        data = b"\n".join(lines) + (b"\n" if lines and case["newline_at_end"] else b"")
        obs.write_bytes(data)
        log = work / "run" / "mission.jsonl"
        cmd = ["monitor", ctx.tiny, "--observations", obs, "--log", log, "--no-html"]
        run = invoke(cmd, how=case["how"], timeout=TIME_LIMIT)
        extra = check_stream_run(run, obs, log, lines, first, valid)
        if not extra and run.code in (0, 1, 2, 5, 6):
            extra += check_resume_with_original(cmd, obs, log, case["seed"], ctx)
        judge(
            SURFACE,
            run,
            MISSION_CODES,
            time_limit=TIME_LIMIT,
            extra=extra,
            collect=collect,
            reproducer={"files": {"obs.jsonl": obs, "mission.jsonl": log}, "seed": case["seed"]},
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)


def check_stream_run(run, obs: Path, log: Path, lines: list[bytes], first: int, valid: list[dict]) -> list[str]:
    found = []
    refused = refused_lines(lines)
    if refused is not None and run.code != 2:
        found.append(f"line {refused} (a key twice, or too long) was not refused: exit {run.code}")
    if run.code == 2:
        m = re.search(re.escape(str(obs)) + r":(\d+)", run.error)
        if not m:
            return ["a stream error that does not name FILE:LINE"]
        n = int(m.group(1))
        if n < first:
            found.append(f"the error names line {n}, before the first changed line {first}")
        if refused is not None and n > refused:
            found.append(f"the error names line {n}, after line {refused} (a key twice, or too long)")
        used = [ln for ln in lines[: n - 1] if ln.strip()]
    elif run.code in (0, 1, 5, 6):
        used = [ln for ln in lines if ln.strip()]
    else:
        return found
    if not log.exists():
        return found + (["no log although lines were used"] if used and run.code != 2 else [])
    try:
        _, steps, summary = logged(log)
    except LogError as e:
        return found + [f"the monitor wrote a log it cannot read back: {e}"]
    observed = [s["observation"] for s in steps if s["observation"] is not None]
    for o, raw in zip(observed, used):
        given = json.loads(raw)
        if o["action"] != given["action"] or any(o["to"].get(k) != v for k, v in given["next"].items()):
            found.append("a logged observation is not the stream's line")
            break
    over = bool(steps) and steps[-1]["status"] != "flying"
    if len(observed) != len(used) and not (over and len(observed) < len(used)):
        found.append(f"{len(observed)} observations logged, {len(used)} stream lines before the end/error")
    if run.code in (0, 1, 5, 6):
        if summary is not None:
            outcome, alerts = summary["outcome"], summary["alerts"]
        else:  # paused: the stream ended before the mission
            outcome, alerts = None, sum(1 for s in steps if s.get("alert"))
            if "paused" not in run.stdout:
                found.append(f"exit {run.code} without a summary and without saying the mission paused")
        if run.code != mission_code(outcome, alerts):
            found.append(f"exit {run.code} but the log says outcome {outcome}, {alerts} alerts")
    return found


def reference(seed: int, ctx: Context):
    """The log of the unchanged stream of mission ``seed``, and its exit code."""
    if seed not in ctx.refs:
        work = Path(tempfile.mkdtemp(dir=ctx.root))
        obs = work / "obs.jsonl"
        obs.write_bytes(b"".join(line(v) + b"\n" for v in ctx.flown[seed].observations()))
        run = invoke(["monitor", ctx.tiny, "--observations", obs, "--log", work / "run" / "mission.jsonl", "--no-html"])
        assert run.code in (0, 1, 5), run.describe()
        ctx.refs[seed] = (comparable(work / "run" / "mission.jsonl"), run.code)
    return ctx.refs[seed]


def check_resume_with_original(cmd, obs: Path, log: Path, seed: int, ctx: Context) -> list[str]:
    """When what the mission has used of the stream is the unchanged mission's start (an error or a
    pause came before any other change), the stream is fixed: --resume must end in the log of the
    unchanged stream."""
    valid = ctx.flown[seed].observations()
    if not log.exists() or not log.read_bytes().strip():
        return []
    used = [
        {"action": s["observation"]["action"], "next": s["observation"]["to"]}
        for s in logged(log)[1]
        if s["observation"] is not None
    ]
    if used != valid[: len(used)]:
        return []  # a different transition was flown: the fixed stream differs from the log
    obs.write_bytes(b"".join(line(v) + b"\n" for v in ctx.flown[seed].observations()))
    again = invoke([*cmd, "--resume"], timeout=TIME_LIMIT)
    ref, code = reference(seed, ctx)
    if again.code != code:
        return [
            f"--resume with the fixed stream ended with exit {again.code}, the stream itself with {code}:\n"
            f"{again.describe()}"
        ]
    if comparable(log) != ref:
        return ["--resume with the fixed stream gave another log than the stream itself"]
    return []


@pytest.fixture(scope="module")
def ctx(flown, tiny, fuzz_root):
    return Context(flown, tiny, fuzz_root, {})


@fuzz_settings(12)
@given(case=stream_cases(how=("fork", "fork", "subprocess")))
def test_mutated_streams_end_in_a_documented_exit_code(case, ctx):
    run_case(case, ctx, collect=False)


@pytest.mark.fuzz
def test_campaign_streams(ctx):
    @campaign(2000)
    @given(case=stream_cases())
    def one(case):
        run_case(case, ctx, collect=True)

    one()
    assert_no_findings(SURFACE)
