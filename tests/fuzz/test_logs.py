"""Fuzzing mission logs: real logs of the tiny scenario with a value changed in a random record
(numbers, strings, decisions, estimates, posteriors, header settings, priors), a key of a record
written twice (the forged value first: a reader keeping the last one sees the original record, and
the hash matches), lines deleted, repeated or swapped, the file cut at a random byte, bytes
flipped, a non-UTF-8 line inserted; then `twinguard monitor --resume` and `twinguard report`.

The log is hash-chained, so the expectation follows from the bytes alone: the first complete line
whose content is not the original's (or that does not parse) must be refused, naming that line; a
file whose complete lines are the original's first lines (whatever follows the last newline: a
cut-short write) is repaired, and the mission completes to the same log. A refused resume leaves
the file alone."""

from __future__ import annotations

import json
import math
import random
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.fuzz.conftest import BASE_SEEDS
from tests.fuzz.harness import MISSION_CODES, OTHER_CODES, assert_no_findings, campaign, fuzz_settings, invoke, judge
from tests.fuzz.outcomes import TALLY
from twinguard.verifier.core import schemas
from twinguard.verifier.core.missionlog import GENESIS, chained, strip_volatile

SURFACE = "log"
TIME_LIMIT = 60.0
ACTIONS = [f"{m}_{d}" for m in ("gentle", "aggressive") for d in ("north", "south", "east", "west")]


DIGITS = "<an integer of 5000 digits>"  # more digits than Python converts by default (4300)


def leaves(node, path=()):
    """(path, value) of every leaf of a record."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from leaves(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from leaves(v, path + (i,))
    else:
        yield path, node


def set_path(node, path, value):
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value


def new_value(rnd: random.Random, old):
    """Another value for a leaf: a near or far number, another string or type."""
    if isinstance(old, bool):
        return rnd.choice([not old, None, 0])
    if isinstance(old, (int, float)):
        return rnd.choice(
            [
                old + 1,
                old - 1,
                -old,
                old * (1 + 1e-12),
                0,
                1e308,
                -1,
                float(old) if isinstance(old, int) else int(old),
                str(old),
                None,
                math.nan,
                2**63,
                DIGITS,
            ]
        )
    if isinstance(old, str):
        return rnd.choice(
            [
                old + "x",
                old.upper(),
                "",
                rnd.choice(ACTIONS),
                "x" * 100_000,
                "\u00e9\U0001f6e9",
                "\udcff",
                None,
                0,
                [old],
            ]
        )
    return rnd.choice([0, "x", {}, [], False])


def dumps(rec) -> str:
    """A record as the monitor writes it (compact, keys in their order)."""
    return json.dumps(rec, separators=(",", ":")).replace(json.dumps(DIGITS), "1" * 5000)


def mutate(rnd: random.Random, data: bytes, op: str, notes: list[str]) -> bytes:
    if op == "truncate":
        return data[: rnd.randrange(len(data) + 1)]
    if op == "flip":
        pos = rnd.randrange(len(data))
        return data[:pos] + bytes([data[pos] ^ rnd.randrange(1, 256)]) + data[pos + 1 :]
    lines = data.split(b"\n")
    tail = lines.pop()  # complete lines, without their newlines
    i = rnd.randrange(len(lines))
    if op == "value":
        rec = json.loads(lines[i])
        target = rnd.choice([p for p, _ in leaves(rec)] or [("kind",)])
        prefer = rnd.choice(["any", "settings", "priors", "estimates", "posteriors", "decision", "hash"])
        picks = [p for p, _ in leaves(rec) if prefer in p]
        if prefer != "any" and picks:
            target = rnd.choice(picks)
        old = rec
        for k in target:
            old = old[k]
        set_path(rec, target, new_value(rnd, old))
        lines[i] = dumps(rec).encode("utf-8", "surrogateescape")
    elif op == "dupkey":
        lines[i] = with_repeated_key(rnd, json.loads(lines[i])).encode("utf-8", "surrogateescape")
    elif op == "downgrade":  # the header claims the old schema without a chain
        rec = json.loads(lines[0])
        rec["schema"] = schemas.MISSION_LOG_1
        lines[0] = dumps(rec).encode()
    elif op == "rechain":  # a value changed, every hash after it written again
        return rechained(rnd, lines, notes) + tail
    elif op == "delete":
        del lines[i]
    elif op == "delete_tail":
        del lines[rnd.randrange(1, len(lines) + 1) :]
    elif op == "duplicate":
        lines.insert(i, lines[i])
    elif op == "swap":
        j = rnd.randrange(len(lines))
        lines[i], lines[j] = lines[j], lines[i]
    elif op == "insert":
        lines.insert(i, rnd.choice([b"\xff\xfe", b"\x80" + lines[i], b"", b"{}", b"[]", b'{"kind":"step"}', b"null"]))
    return b"".join(line + b"\n" for line in lines) + tail


def with_repeated_key(rnd: random.Random, rec: dict) -> str:
    """``rec`` as one line in which one object (the record, or one inside it: a plan, a
    posterior, the settings) names one of its keys twice, a forged value before the true one."""
    objects = []

    def walk(node):
        if isinstance(node, dict):
            if node:
                objects.append(node)
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(rec)
    target = rnd.choice(objects)
    key = rnd.choice(list(target))

    def dump(node) -> str:
        if isinstance(node, dict):
            pairs = [f"{json.dumps(k)}:{dump(v)}" for k, v in node.items()]
            if node is target:
                pairs.insert(list(node).index(key), f"{json.dumps(key)}:{json.dumps(new_value(rnd, node[key]))}")
            return "{" + ",".join(pairs) + "}"
        if isinstance(node, list):
            return "[" + ",".join(dump(v) for v in node) + "]"
        return dumps(node)

    return dump(rec)


def rechained(rnd: random.Random, lines: list[bytes], notes: list[str]) -> bytes:
    try:
        recs = [json.loads(line) for line in lines]
    except ValueError:  # an earlier mutation broke a line
        return b"".join(line + b"\n" for line in lines)
    i = rnd.randrange(len(recs))
    target = rnd.choice([p for p, _ in leaves(recs[i]) if p[0] not in ("prev", "hash")])
    old = recs[i]
    for k in target:
        old = old[k]
    set_path(recs[i], target, new_value(rnd, old))
    notes.append(".".join([str(recs[i].get("kind"))] + ["#" if isinstance(k, int) else str(k) for k in target]))
    prev, out = GENESIS, []
    for rec in recs:
        try:
            rec = chained({k: v for k, v in rec.items() if k not in ("prev", "hash")}, prev)
        except ValueError:  # not strict JSON: leave the hash as it was
            rec = {**rec, "prev": prev}
        prev = rec["hash"]
        out.append(dumps(rec).encode("utf-8", "surrogateescape") + b"\n")
    return b"".join(out)


OPS = ["value"] * 6 + [
    "dupkey",
    "dupkey",
    "delete",
    "delete_tail",
    "duplicate",
    "swap",
    "insert",
    "truncate",
    "truncate",
    "flip",
    "flip",
    "downgrade",
    "rechain",
]


@st.composite
def log_cases(draw, how=("fork",) * 9 + ("subprocess",)) -> dict:
    return {
        "seed": draw(st.sampled_from(list(BASE_SEEDS))),
        "ops": draw(st.lists(st.sampled_from(OPS), min_size=1, max_size=2)),
        "rnd": draw(st.randoms(use_true_random=False)),
        "html": draw(st.sampled_from([True, False, False])),
        "how": draw(st.sampled_from(how)),
    }


# -- what must happen ---------------------------------------------------------------------------------


def canonical(rec: dict) -> str | None:
    """A record's content as its hash covers it (None: not strict JSON, so no hash can match)."""
    try:
        return json.dumps(rec, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    except ValueError:
        return None


def strict(pairs):
    """json's object hook that refuses a key named twice (this test's own check)."""
    if len({k for k, _ in pairs}) != len(pairs):
        raise ValueError("a key named twice")
    return dict(pairs)


def expectation(data: bytes, original: list[dict]):
    """("refuse", line) -- the first line the reader must stop at -- or ("repair", None)."""
    lines = data.split(b"\n")
    lines.pop()  # after the last newline: a cut-short write
    parsed = []
    for n, raw in enumerate(lines, 1):
        try:
            rec = json.loads(raw.decode("utf-8"), object_pairs_hook=strict)
        except (UnicodeDecodeError, ValueError, RecursionError):
            return "refuse", n
        if not isinstance(rec, dict) or "kind" not in rec:
            return "refuse", n
        parsed.append(rec)
    for n, rec in enumerate(parsed, 1):
        if n > len(original) or canonical(rec) is None or canonical(rec) != canonical(original[n - 1]):
            return "refuse", n
    return "repair", None


def names_line(run, n: int) -> bool:
    return f"mission.jsonl:{n}:" in run.error


def run_case(case: dict, flown, tiny: Path, root: Path, *, collect: bool) -> None:
    base = flown[case["seed"]]
    data, notes = base.data, []
    for op in case["ops"]:
        if data.count(b"\n") == 0:
            break
        data = mutate(case["rnd"], data, op, notes)
    rechain = "rechain" in case["ops"]
    downgraded = b'"schema":"%s"' % schemas.MISSION_LOG_1.encode() in data.split(b"\n", 1)[0]
    want, line_no = expectation(data, base.records)
    work = Path(tempfile.mkdtemp(dir=root))
    try:
        run_dir = work / "run"
        shutil.copytree(base.folder, run_dir)
        log = run_dir / "mission.jsonl"
        log.write_bytes(data)
        if want == "repair" and data.count(b"\n") < len(base.records):
            # cut before the summary: as a kill leaves it, the final policy map is not written yet
            (run_dir / "policy_final.json").unlink()
        keep = work / "mutated.jsonl"
        keep.write_bytes(data)
        repro = {"files": {"mutated.jsonl": keep}, "seed": case["seed"], "ops": case["ops"]}

        # a header cut short took the mission's settings with it: the user gives the seed again
        seed = [] if b"\n" in data else ["--seed", case["seed"]]
        resume = invoke(
            ["monitor", tiny, "--log", log, "--resume", "--no-html", *seed], how=case["how"], timeout=TIME_LIMIT
        )
        extra = []
        if rechain:
            # the chain cannot see it; the monitor recomputes what it can (counted, not required)
            TALLY.note(
                "re-chained edits (not required to be refused; the monitor recomputes what it can)",
                ("refused: " if resume.code == 2 else f"accepted (exit {resume.code}): ") + ", ".join(notes),
            )
        elif want == "refuse" and downgraded:  # no chain to check: any broken line may be named
            if resume.code != 2:
                extra.append(f"a log claiming the old schema was resumed (exit {resume.code})")
        elif want == "refuse":
            if resume.code != 2 or not names_line(resume, line_no):
                extra.append(f"a changed line {line_no} was not refused naming it (exit {resume.code}: {resume.error})")
            if log.read_bytes() != data:
                extra.append("a refused --resume changed the log")
        else:
            extra += repaired(resume, log, base)
        judge(
            SURFACE, resume, MISSION_CODES, time_limit=TIME_LIMIT, extra=extra, collect=collect, reproducer=dict(repro)
        )

        report = invoke(
            ["report", run_dir] + ([] if case["html"] else ["--no-html"]), how=case["how"], timeout=TIME_LIMIT
        )
        extra = []
        if not rechain and not downgraded:
            if want == "refuse" and (report.code != 2 or not names_line(report, line_no)):
                extra.append(
                    f"report: a changed line {line_no} was not refused naming it (exit {report.code}: {report.error})"
                )
            if want == "repair" and report.code != 0:
                extra.append(f"report of a repaired mission: exit {report.code}")
        judge(SURFACE, report, OTHER_CODES, time_limit=TIME_LIMIT, extra=extra, collect=collect, reproducer=dict(repro))
    finally:
        shutil.rmtree(work, ignore_errors=True)


def repaired(run, log: Path, base) -> list[str]:
    """A log cut short (or left whole) resumes to the mission it was: the same exit code, the same records."""
    if run.code != base.code:
        return [f"--resume of a repairable log: exit {run.code}, the mission itself ended with {base.code}"]
    try:
        now = [json.loads(line) for line in log.read_bytes().decode().splitlines()]
    except ValueError as e:
        return [f"--resume left a log that does not parse ({e})"]
    if len(now) != len(base.records):
        return [f"--resume of a repairable log gave {len(now)} records, the mission has {len(base.records)}"]
    for n, (a, b) in enumerate(zip(now, base.records), 1):
        if strip_volatile(a) != strip_volatile(b):
            return [f"--resume of a repairable log: line {n} differs from the mission's"]
    if not all((log.parent / f).exists() for f in ("policy_t0.json", "policy_final.json")):
        return ["--resume of a repairable log did not restore the policy maps"]
    return []


@fuzz_settings(8)
@given(case=log_cases(how=("fork", "fork", "subprocess")))
def test_mutated_logs_are_refused_or_repaired(case, flown, tiny, fuzz_root):
    run_case(case, flown, tiny, fuzz_root, collect=False)


@pytest.mark.fuzz
def test_campaign_logs(flown, tiny, fuzz_root):
    @campaign(700)
    @given(case=log_cases())
    def one(case):
        run_case(case, flown, tiny, fuzz_root, collect=True)

    one()
    assert_no_findings(SURFACE)
