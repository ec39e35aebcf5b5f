"""Concurrent writers (issue 24, item 3): two twinguard runs on one run folder, the second started at
a random moment of the first -- a monitor fed line by line on stdin (it waits for the next line,
holding its folder), a simulated monitor, a campaign; then `--resume`, the same command again, or a
campaign into a mission's folder. Real processes, `python -m twinguard`.

The rules, whatever the interleaving: every run ends in a documented exit code with one error line;
a refusal for a folder in use names the other run's process; a second run started while the first
one provably holds the folder (it has logged a record and waits on its stream) is refused so; and
the folder ends valid -- its logs read back (chain and shape), each is the uninterrupted mission's,
`report` renders the folder, and no lock file is left."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from tests.fuzz.harness import CAMPAIGN_SEED, MISSION_CODES, ROOT, Run, assert_no_findings, campaign_size, judge
from tests.fuzz.outcomes import TALLY
from twinguard.verifier.core.files import LOCK
from twinguard.verifier.core.missionlog import read_log, strip_volatile

SURFACE = "concurrent writers"
SEED = 3  # the mission flown (tiny scenario)
TIME_LIMIT = 180.0
FIRST = ("stream", "simulate", "campaign")
SECOND = {"stream": ("resume", "again"), "simulate": ("resume", "again", "campaign"), "campaign": ("again",)}


def _env() -> dict:
    env = {k: v for k, v in os.environ.items() if k != "TWINGUARD_DEBUG"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    return env


def start(args, stdin=subprocess.DEVNULL) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "twinguard", *map(str, args)],
        env=_env(),
        stdin=stdin,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )


def finish(proc: subprocess.Popen, args, t0: float, feed: bytes | None = None) -> Run:
    """Wait for ``proc`` (giving it ``feed`` on stdin, then end of file) as a harness Run."""
    try:
        out, err = proc.communicate(feed, timeout=TIME_LIMIT)
        code = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        code = None
    text = [x.decode(errors="replace") for x in (out, err)]
    return Run([str(a) for a in args], code, text[0], text[1], time.monotonic() - t0, "subprocess")


def lines_in(path: Path) -> int:
    try:
        return path.read_bytes().count(b"\n")
    except OSError:
        return 0


def command(kind: str, tiny: Path, run: Path) -> tuple[list, bool]:
    """A first writer's command line, and whether it reads its observations on stdin."""
    if kind == "stream":
        return ["monitor", tiny, "--observations", "-", "-o", run, "--no-html"], True
    if kind == "simulate":
        return ["monitor", tiny, "--seed", SEED, "-o", run, "--no-html"], False
    return ["campaign", tiny, "--runs", 2, "--seed", 0, "--workers", 0, "-o", run, "--no-html"], False


def second_command(first: str, kind: str, tiny: Path, run: Path) -> tuple[list, bool]:
    """The second writer: the first's command with --resume, the same again, or a campaign."""
    if kind == "campaign":
        return command("campaign", tiny, run)
    args, stdin = command(first, tiny, run)
    return ([*args, "--resume"] if kind == "resume" else args), stdin


def run_round(first: str, second: str, rnd: random.Random, ctx: dict, *, wait: bool, collect: bool) -> None:
    """One round: ``first`` starts; ``second`` starts once the first holds the folder and waits on
    its stream (``wait``, for a stream run) or after a random pause; then the first finishes."""
    stream = b"".join(json.dumps(o).encode() + b"\n" for o in ctx["flown"].observations())
    lines = stream.splitlines(keepends=True)
    work = Path(tempfile.mkdtemp(dir=ctx["root"]))
    run = work / "run"
    try:
        a_args, a_stdin = command(first, ctx["tiny"], run)
        t0 = time.monotonic()
        a = start(a_args, subprocess.PIPE if a_stdin else subprocess.DEVNULL)
        given = rnd.randint(0, len(lines) - 1) if a_stdin else 0
        if a_stdin:  # some lines now, the rest after the second run
            a.stdin.write(b"".join(lines[:given]))
            a.stdin.flush()
        if a_stdin and wait:
            deadline = time.monotonic() + 60
            while lines_in(run / "mission.jsonl") < given + 2 and a.poll() is None and time.monotonic() < deadline:
                time.sleep(0.02)
        else:
            time.sleep(rnd.uniform(0.0, 4.0))
        # the first has logged t = given and waits for the next line: it holds the folder
        holds = a_stdin and a.poll() is None and lines_in(run / "mission.jsonl") >= given + 2
        b_args, b_stdin = second_command(first, second, ctx["tiny"], run)
        t1 = time.monotonic()
        b = start(b_args, subprocess.PIPE if b_stdin else subprocess.DEVNULL)
        b_run = finish(b, b_args, t1, stream if b_stdin else None)
        held = holds and a.poll() is None
        a_run = finish(a, a_args, t0, b"".join(lines[given:]) if a_stdin else None)
        TALLY.note(
            "concurrent writers: first + second -> exit codes", f"{first} + {second} -> {a_run.code}, {b_run.code}"
        )
        extra = check(a, b, a_run, b_run, held, run, ctx)
        repro = {"first": first, "second": second, "given": given}
        judge(SURFACE, b_run, MISSION_CODES, time_limit=TIME_LIMIT, collect=collect, reproducer=dict(repro))
        judge(SURFACE, a_run, MISSION_CODES, time_limit=TIME_LIMIT, extra=extra, collect=collect, reproducer=repro)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def check(a, b, a_run: Run, b_run: Run, held: bool, run: Path, ctx: dict) -> list[str]:
    """The rules of the round (module docstring); the problems found."""
    found = []
    for other, r in ((b, a_run), (a, b_run)):
        if "is in use" in r.error and f"process {other.pid} " not in r.error:
            found.append(f"a refusal for a folder in use that does not name the other run ({other.pid}): {r.error}")
    if held and not (b_run.code == 2 and f"is in use: process {a.pid} " in b_run.error):
        found.append(f"a second writer ran while the first held the folder: exit {b_run.code}: {b_run.error}")
    if (run / LOCK).exists():
        found.append("a lock file was left behind")
    logs = sorted(run.glob("*.jsonl"))
    if not logs:
        return found + ["no log at all: neither run flew"]
    for log in logs:
        try:
            _, steps, summary, _ = read_log(log, repair=False)
        except Exception as e:  # any failure to read back is the finding
            found.append(f"{log.name} does not read back: {e}")
            continue
        want = ctx["steps"] if log.name == "mission.jsonl" else ctx["campaign"].get(log.name)
        if summary is None:
            found.append(f"{log.name} has no summary although a run finished")
        elif strip_volatile(steps) != want:
            found.append(f"{log.name} is not the uninterrupted mission's log")
    report = subprocess.run(
        [sys.executable, "-m", "twinguard", "report", run, "--no-html"],
        env=_env(),
        capture_output=True,
        timeout=TIME_LIMIT,
    )
    if report.returncode != 0:
        found.append(f"report of the folder: exit {report.returncode}: {report.stderr.decode()[-300:]}")
    return found


@pytest.fixture(scope="module")
def ctx(flown, tiny, fuzz_root):
    """The uninterrupted mission (its steps) and campaign (its logs' steps) to compare with."""
    root = fuzz_root / "concurrent"
    root.mkdir(exist_ok=True)
    camp = root / "reference-campaign"
    r = subprocess.run(
        [sys.executable, "-m", "twinguard", *map(str, command("campaign", tiny, camp)[0])],
        env=_env(),
        capture_output=True,
        timeout=TIME_LIMIT,
    )
    assert r.returncode in (0, 1, 5), r.stderr.decode()
    logs = {p.name: strip_volatile(read_log(p, repair=False)[1]) for p in camp.glob("mission-seed*.jsonl")}
    mission = flown[SEED]
    return {"flown": mission, "tiny": tiny, "root": root, "steps": strip_volatile(mission.steps), "campaign": logs}


def test_two_writers_on_one_folder(ctx):
    """The bounded sample: a monitor waiting on its stream and its --resume (which must be
    refused), then a simulated monitor and the same command again at a random moment."""
    run_round("stream", "resume", random.Random(1), ctx, wait=True, collect=False)
    run_round("simulate", "again", random.Random(2), ctx, wait=False, collect=False)


@pytest.mark.fuzz
def test_campaign_concurrent_writers(ctx):
    rnd = random.Random(CAMPAIGN_SEED)
    for _ in range(campaign_size(60)):
        first = rnd.choice(FIRST)
        run_round(first, rnd.choice(SECOND[first]), rnd, ctx, wait=rnd.random() < 0.6, collect=True)
    assert_no_findings(SURFACE)
