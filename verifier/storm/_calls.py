"""Storm's log and errors: what Storm prints on fd 1 is captured (stdout stays ours), and its bare
RuntimeErrors become twinguard errors that name the problem, with the log's own words where the
exception has none."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import stormpy
from stormpy import developer

from twinguard.verifier.core.errors import StormFailure, TwinguardError

developer.set_log_level(developer.LogLevel.ERR)

T = TypeVar("T")

STORM_ERRORS = (RuntimeError, stormpy.exceptions.StormError)
stage_pipe = None  # in an isolated child (_isolate.run_isolated): where stage() reports


def stage(text: str) -> None:
    """Tell the parent, if this is an isolated child, what Storm is doing now (for its messages)."""
    if stage_pipe is not None:
        try:
            stage_pipe.send(("stage", text))
        except (OSError, ValueError):
            pass


def interruptible() -> None:
    """Let Ctrl-C interrupt a blocking read again after Storm ran. Storm's model builder saves and
    restores the SIGINT handler with C ``signal()``, which re-installs Python's handler with
    SA_RESTART: a read waiting for input (a monitor reading an observation stream) is then restarted
    by the kernel after the signal, and Python raises KeyboardInterrupt only when a line arrives.
    ``siginterrupt`` clears the flag again (from any thread; the handler itself is Python's)."""
    with contextlib.suppress(OSError, ValueError):
        signal.siginterrupt(signal.SIGINT, True)


@contextlib.contextmanager
def storm_log() -> Iterator[dict[str, str]]:
    """Capture what Storm prints (on fd 1) while the block runs; ``log["text"]`` holds it after.
    Every model build runs in one (directly or through :func:`call`); leaving it makes Ctrl-C
    interrupt blocking reads again (:func:`interruptible`)."""
    sys.stdout.flush()
    out = {"text": ""}
    saved = os.dup(1)
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 1)
        try:
            yield out
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)
            tmp.seek(0)
            out["text"] = tmp.read().decode(errors="replace")
            interruptible()


def storm_message(err: BaseException, log: str) -> str:
    """Storm's error without its exception class; the log's ERROR lines when the exception is bare."""
    msg = str(err).strip()
    msg = re.sub(r"^[A-Za-z]+Exception:\s*", "", msg)
    logged = [
        re.sub(r"^(ERROR|WARN)\s*\([^)]*\):\s*", "", line).strip()
        for line in log.splitlines()
        if line.startswith(("ERROR", "WARN"))
    ]
    if msg in ("std::exception", "") and logged:
        return "; ".join(logged)
    return msg


def locate_identifier(path: str, message: str) -> tuple[int | None, int | None]:
    """Best effort: the first line of the file that mentions the identifier an error names."""
    m = re.search(r"(?:variable|identifier|constant|label)\s+'([^']+)'", message)
    if not m:
        return None, None
    name = m.group(1)
    with contextlib.suppress(OSError, UnicodeDecodeError):
        for i, line in enumerate(Path(path).read_text().splitlines(), 1):
            code = line.split("//")[0]
            hit = re.search(r"(?<![A-Za-z0-9_])" + re.escape(name) + r"(?![A-Za-z0-9_])", code)
            if hit:
                return i, hit.start() + 1
    return None, None


def _locate_command(path: str, message: str) -> int | None:
    """Best effort: the line of the command an error message quotes (by its action and guard)."""
    m = re.search(r"command '\[(\w*)\]\s*([^-]*)->", message)
    if not m:
        return None
    action = f"[{m.group(1)}]"
    with contextlib.suppress(OSError, UnicodeDecodeError):
        lines = Path(path).read_text().splitlines()
        hits = [i for i, line in enumerate(lines, 1) if action in line.split("//")[0]]
        if len(hits) == 1 or (hits and m.group(1)):
            return hits[0]
    return None


def call(
    fn: Callable[..., T],
    *args: Any,
    what: str,
    error: type[TwinguardError] = StormFailure,
    file: str | None = None,
    **kwargs: Any,
) -> T:
    """Call into Storm; a RuntimeError becomes ``error`` (a StormFailure unless the caller knows the
    input is to blame, e.g. a build of a user's model) naming ``what`` and Storm's log."""
    stage(what)
    with storm_log() as log:
        try:
            return fn(*args, **kwargs)
        except STORM_ERRORS as e:
            err = e
    msg = storm_message(err, log["text"])
    if error is StormFailure:
        raise StormFailure(f"Storm failed while {what}: {msg}")
    line = _locate_command(file, msg) if file else None
    raise error(f"{msg} (while {what})", file=file, line=line)


def versions() -> dict[str, str]:
    """stormpy's and Storm's versions."""
    import stormpy.info

    return {"stormpy": stormpy.__version__, "storm": stormpy.info.storm_version()}
