"""Running ``twinguard`` on fuzzed input, and the rules every run must keep.

Three ways to run a command, all returning a :class:`Run`:

* ``clirunner`` -- click's CliRunner in this process (verify and inspect run Storm in a child of
  their own, so a crash there cannot take the test process down);
* ``fork`` -- the command in a forked child of this process, with fds 0/1/2 redirected: a real
  process (a signal shows as a negative return code, anything written to the fds is seen) that
  starts in milliseconds because twinguard and Storm are imported already;
* ``subprocess`` -- ``python -m twinguard`` from scratch, exactly as a user runs it.

:func:`problems` is the rule book: a documented exit code, a one-line ``error: ...`` as the last
line of stderr for exit 2 and 4, no traceback, no "internal error", no signal, within the time limit.
"""

from __future__ import annotations

import faulthandler
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from click.testing import CliRunner
from hypothesis import HealthCheck, seed, settings

from tests.fuzz.known import known_defect
from tests.fuzz.outcomes import TALLY, message_kind
from twinguard.verifier.cli import main

ROOT = Path(__file__).resolve().parents[2]
MAX_MESSAGE = 3000  # characters of the error line (the library cuts messages at 1000 + hint)
CERTIFICATE = ("certificate", "disagreement between storm and the re-check")

# the exit codes of README "Guarantees and limits"
VERIFY_CODES = {0, 1, 2, 3, 4}  # holds / nothing to decide, violated, bad input, inconclusive, Storm
MISSION_CODES = {0, 1, 2, 4, 5, 6}  # goal, crash, bad input, Storm, alert, unfinished
OTHER_CODES = {0, 2}  # inspect, generate, report, ...


def mission_code(outcome: str | None, alerts: int) -> int:
    """A mission's exit code by README's rule: 1 crash, else 5 an alert, else 6 unfinished, else 0."""
    return 1 if outcome == "crash" else 5 if alerts else 6 if outcome != "goal" else 0


# the library calls that commands make lazily: imported here once, so forked runs start at once
import twinguard.reports  # noqa: E402
import twinguard.verifier.monitor  # noqa: E402
import twinguard.verifier.planning  # noqa: E402
import twinguard.verifier.storm  # noqa: E402,F401


def campaign_size(n: int) -> int:
    """The examples of a campaign: ``n`` times TWINGUARD_FUZZ_SCALE (default 1; 0.1 for a quick look)."""
    return max(1, round(n * float(os.environ.get("TWINGUARD_FUZZ_SCALE", "1"))))


CAMPAIGN_SEED = int(os.environ.get("TWINGUARD_FUZZ_SEED", "0"))


def fuzz_settings(n: int, **kw) -> settings:
    """Hypothesis settings for the default suite's sample: n examples of a slow, external system
    under test, derandomised (the same inputs on every run and machine; no example database)."""
    kw.setdefault("derandomize", True)
    return settings(max_examples=n, deadline=None, suppress_health_check=list(HealthCheck), **kw)


def campaign(n: int):
    """Settings of a long campaign (``pytest -m fuzz``): ``campaign_size(n)`` examples drawn from
    the seed TWINGUARD_FUZZ_SEED (default 0): reproducible, and another seed explores anew."""

    def decorate(test):
        return seed(CAMPAIGN_SEED)(fuzz_settings(campaign_size(n), derandomize=False, database=None)(test))

    return decorate


@dataclass
class Run:
    args: list[str]
    code: int | None  # None: stopped at the time limit; negative: died by that signal
    stdout: str
    stderr: str
    seconds: float
    how: str

    @property
    def error(self) -> str:
        """The last line of stderr (the "error: ..." line of exit 2 and 4), or the error line of a
        syntax error, which README documents followed by the offending line and a caret."""
        lines = [line for line in re.split(r"[\r\n]", self.stderr) if line.strip()]
        for k in (2, 3):  # the error line, the offending line (cut if long), maybe the caret
            if (
                len(lines) >= k
                and lines[-k].startswith("error:")
                and "syntax error" in lines[-k]
                and all(line.startswith(" ") and len(line) <= MAX_MESSAGE for line in lines[-k + 1 :])
                and (k == 2 or re.fullmatch(r"\s*\^\s*", lines[-1]))
            ):
                return lines[-k]
        return lines[-1] if lines else ""

    def describe(self) -> str:
        return (
            f"$ twinguard {' '.join(_short(a) for a in self.args)}  [{self.how}]\n"
            f"exit {self.code} after {self.seconds:.1f} s\n--- stdout\n{self.stdout[-2000:]}"
            f"\n--- stderr\n{self.stderr[-3000:]}"
        )


def _short(arg: str, limit: int = 200) -> str:
    return arg if len(arg) <= limit else f"{arg[:limit]}...({len(arg)} chars)"


def invoke(args, *, how: str = "fork", timeout: float = 120.0, cwd: Path | None = None) -> Run:
    args = [str(a) for a in args]
    t0 = time.monotonic()
    if how == "clirunner":
        code, out, err = _clirunner(args)
    elif how == "fork":
        code, out, err = _forked(args, timeout, cwd)
    elif how == "subprocess":
        code, out, err = _subprocess(args, timeout, cwd)
    else:
        raise ValueError(how)
    return Run(args, code, out, err, time.monotonic() - t0, how)


def _clirunner(args):
    result = CliRunner().invoke(main, args, catch_exceptions=True)
    err = result.stderr
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        # what the real interpreter would print for an exception that escaped the command
        err += "".join(traceback.format_exception(*result.exc_info))
    return result.exit_code, result.stdout, err


def _forked(args, timeout, cwd):
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        pid = os.fork()
        if pid == 0:  # the child: become `twinguard ARGS`
            code = 70
            try:
                os.setpgid(0, 0)  # one process group: killed as a whole
                faulthandler.disable()
                os.environ.pop("TWINGUARD_DEBUG", None)
                if cwd is not None:
                    os.chdir(cwd)
                null = os.open(os.devnull, os.O_RDONLY)
                os.dup2(null, 0)
                os.dup2(out.fileno(), 1)
                os.dup2(err.fileno(), 2)
                sys.stdin = open(0, encoding="utf-8", closefd=False)
                sys.stdout = open(1, "w", encoding="utf-8", errors="surrogateescape", closefd=False)
                sys.stderr = open(2, "w", encoding="utf-8", errors="backslashreplace", closefd=False)
                sys.argv = ["twinguard", *args]
                try:
                    main.main(args=args, prog_name="twinguard")
                    code = 0
                except SystemExit as e:
                    if e.code is None or isinstance(e.code, int):
                        code = e.code or 0
                    else:
                        print(e.code, file=sys.stderr)
                        code = 1
                except BaseException:
                    traceback.print_exc()
                    code = 1
            finally:
                try:
                    sys.stdout.flush()
                    sys.stderr.flush()
                finally:
                    os._exit(code)
        code = _wait(pid, timeout)
        return code, _read(out), _read(err)


def _wait(pid: int, timeout: float) -> int | None:
    """The child's exit code (None: killed at the time limit). Its process group is killed before
    the child is reaped, so the group's id cannot belong to anyone else yet."""
    deadline = time.monotonic() + timeout
    stopped = False
    while os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is None:
        if time.monotonic() > deadline:
            _kill_group(pid)
            stopped = True
            break
        time.sleep(0.002)
    _kill_group(pid)  # children the command left behind
    _, status = os.waitpid(pid, 0)
    return None if stopped else os.waitstatus_to_exitcode(status)


def _kill_group(pgid: int) -> None:
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _read(f) -> str:
    f.seek(0)
    return f.read().decode("utf-8", errors="replace")


def _subprocess(args, timeout, cwd):
    env = {k: v for k, v in os.environ.items() if k != "TWINGUARD_DEBUG"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    proc = subprocess.Popen(
        [sys.executable, "-m", "twinguard", *args],
        cwd=cwd,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        out, err = proc.communicate(timeout=timeout)
        code = proc.returncode
    except subprocess.TimeoutExpired:
        _kill_group(proc.pid)
        out, err = proc.communicate()
        code = None
    finally:
        _kill_group(proc.pid)
    return code, out.decode("utf-8", "replace"), err.decode("utf-8", "replace")


# ------------------------------------------------------------------------------------------
# the rules


def is_certificate_disagreement(run: Run) -> bool:
    text = (run.error + " " + run.stdout).lower()
    return run.code == 4 and any(c in text for c in CERTIFICATE)


def problems(run: Run, codes: set[int], *, time_limit: float) -> list[str]:
    """What is wrong with ``run`` (an empty list: nothing)."""
    found = []
    if run.code is None:
        return [f"no answer within {time_limit:g} s (stopped)"]
    if run.code < 0:
        try:
            name = signal.Signals(-run.code).name
        except ValueError:
            name = f"signal {-run.code}"
        found.append(f"died by {name}")
    both = run.stdout + "\n" + run.stderr
    if "Traceback" in both:
        found.append("a Python traceback in the output")
    if "internal error" in both:
        found.append("an 'internal error'")
    if run.code >= 0 and run.code not in codes:
        found.append(f"exit code {run.code}, not one of {sorted(codes)}")
    errors = [line for line in re.split(r"[\r\n]", run.stderr) if line.startswith("error:")]
    if run.code in (2, 4) and not (run.code == 4 and not errors and is_certificate_disagreement(run)):
        if len(errors) != 1:
            found.append(f"exit {run.code} with {len(errors)} 'error:' lines on stderr")
        elif run.error != errors[0]:
            found.append(f"exit {run.code}: the error message is not one line at the end of stderr")
        elif len(errors[0]) > MAX_MESSAGE:
            found.append(f"exit {run.code}: an error line of {len(errors[0])} characters")
        if run.code == 4 and not is_certificate_disagreement(run):
            found.append(f"exit 4 (Storm failure): {message_kind(run.error)}")
    elif run.code not in (2, 4) and errors:
        found.append(f"exit {run.code} with an 'error:' line")
    if run.seconds > time_limit:
        found.append(f"took {run.seconds:.0f} s, more than {time_limit:g} s")
    return found


def kind_of(run: Run) -> str:
    """The outcome's kind for the tally: the error's kind, or the first word of the summary."""
    if run.code is None:
        return "stopped at the time limit"
    if run.code in (2, 4) and run.error.startswith("error:"):
        return message_kind(run.error)
    if is_certificate_disagreement(run):
        return "certificate disagreement"
    first = run.stdout.strip().split("\n", 1)[0]
    return message_kind(first, words=4) if first else "(no output)"


class Findings(AssertionError):
    pass


def judge(
    surface: str,
    run: Run,
    codes: set[int],
    *,
    time_limit: float,
    extra: list[str] = (),
    collect: bool = False,
    reproducer: dict | None = None,
) -> list[str]:
    """Count ``run`` and apply the rules (plus ``extra`` problems found by the caller); problems of
    a known defect (tests/fuzz/known.py) are counted as that defect. Any other problem: a sample
    test raises at once (Hypothesis then shrinks the input); a campaign (``collect``) keeps the
    finding with its reproducer and goes on."""
    found = problems(run, codes, time_limit=time_limit) + list(extra)
    known = {known_defect(p, run.stderr) for p in found}
    if found and None not in known:
        TALLY.count(surface, run.code, "known defect: " + ", ".join(sorted(known)), run.seconds)
        return []
    TALLY.count(surface, run.code, kind_of(run), run.seconds)
    if found:
        if collect:
            save_finding(surface, found, run, reproducer or {})
        else:
            raise Findings("; ".join(found) + "\n" + run.describe())
    return found


FINDINGS_DIR = Path(os.environ.get("TWINGUARD_FUZZ_FINDINGS", Path(tempfile.gettempdir()) / "twinguard-fuzz-findings"))


def save_finding(surface: str, found: list[str], run: Run, reproducer: dict) -> None:
    """Keep the first few reproducers of each kind of finding in FINDINGS_DIR/SURFACE/: NNNN.json
    (problems, command, output, details) and the input files (``reproducer["files"]``: name -> path)."""
    kinds = [message_kind(p, words=6) for p in found]
    same = sum(1 for f in TALLY.findings[surface] if [message_kind(p, words=6) for p in f["problems"]] == kinds)
    files = reproducer.pop("files", {})
    entry = {"run": run.describe()}
    if same < 3:
        folder = FINDINGS_DIR / surface
        folder.mkdir(parents=True, exist_ok=True)
        n = sum(1 for _ in folder.glob("*.json"))
        path = folder / f"{n:04d}.json"
        for name, src in files.items():
            if Path(src).is_file():
                shutil.copyfile(src, folder / f"{n:04d}-{name}")
        path.write_text(
            json.dumps(
                {
                    "problems": found,
                    "args": run.args,
                    "code": run.code,
                    "stdout": run.stdout[-5000:],
                    "stderr": run.stderr[-5000:],
                    "files": sorted(files),
                    **reproducer,
                },
                indent=1,
                default=repr,
            )
        )
        entry["saved"] = str(path)
    TALLY.find(surface, found, entry)


def assert_no_findings(surface: str) -> None:
    """The end of a campaign: every finding of ``surface``, with where its reproducer is."""
    found = TALLY.findings[surface]
    assert not found, f"{len(found)} findings on {surface}:\n" + "\n".join(
        f"- {'; '.join(f['problems'])}  ({f.get('saved', 'not saved: same kind as an earlier one')})"
        for f in found[:50]
    )
