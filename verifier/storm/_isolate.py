"""Storm in a child process: a user's file can make Storm die by a signal (SIGFPE on ``1/0``,
SIGSEGV on very deep expressions) or run out of time or memory. :func:`run_isolated` runs the work
in a forked child (which sees the parent's models), watches its time and memory, and turns every
way it can end into a result or a twinguard error: nothing a file does kills twinguard itself."""

from __future__ import annotations

import faulthandler
import multiprocessing as mp
import os
import signal
import time
from collections.abc import Callable
from typing import Any, TypeVar

from twinguard.verifier.core.errors import LimitError, ModelError, StormFailure, TwinguardError, UsageError
from twinguard.verifier.core.processes import die_with_parent

from . import _calls
from ._calls import storm_log

T = TypeVar("T")

_PAGE = os.sysconf("SC_PAGE_SIZE")


def _own_memory(pid: int) -> int:
    """Anonymous resident memory of a process in bytes (0 if it is gone): what it allocated itself
    (its heap, Storm's matrices), and not the pages of file mappings (shared libraries, mmaps) that a
    forked child touches again after its parent had them resident. It is statm's resident minus its
    shared (file and shmem) pages, which is RssAnon of /proc/PID/status, read without parsing."""
    try:
        with open(f"/proc/{pid}/statm") as f:
            fields = f.read().split()
        return max(0, int(fields[1]) - int(fields[2])) * _PAGE
    except (OSError, ValueError, IndexError):
        return 0


class Crashed(ModelError):
    """The child died without an answer (a signal, or an exit)."""

    def __init__(self, message: str, *, reason: str, **kw: Any) -> None:
        super().__init__(message, **kw)
        self.reason = reason


def _child(parent, writer, fn, args, kwargs):
    die_with_parent(parent)
    _calls.stage_pipe = writer  # stage() reports to the parent from now on
    faulthandler.disable()  # a crash is the parent's to report, in one line
    try:
        with storm_log():
            result = fn(*args, **kwargs)
        writer.send(("ok", result))
    except TwinguardError as e:
        writer.send(("error", e))
    except BaseException as e:
        writer.send(("internal", f"{type(e).__name__}: {e}"))
    finally:
        writer.close()


def _signal_name(code: int | None) -> str:
    if code is None or code >= 0:
        return f"exit code {code}"
    try:
        return signal.Signals(-code).name
    except ValueError:
        return f"signal {-code}"


def run_isolated(
    fn: Callable[..., T],
    *args: Any,
    what: str,
    file: str | None = None,
    seconds: float | None = None,
    memory: int | None = None,
    memory_hint: str = "",
    **kwargs: Any,
) -> T:
    """``fn(*args, **kwargs)`` in a forked child; its (picklable) result, or:

    * the child's twinguard error, re-raised as it was;
    * ModelError "Storm crashed (SIGFPE) while <stage>" (exit 2) when the child dies by a signal;
    * LimitError when it runs past ``seconds`` or its own (anonymous) resident memory grows by more
      than ``memory`` bytes (exit 2; ``memory_hint`` says which limit that is). File pages it maps
      (shared libraries, mmaps the parent had resident) are not its growth and do not count.
    The child reports its stages (``_log.stage``), so every message says what Storm was doing."""
    if mp.current_process().daemon:
        # a daemonic process (a Dask worker started with its default daemon = True) may not fork
        raise UsageError(
            f"{what} needs a child process, and this process is a daemon (a Dask worker?)",
            hint="start Dask workers with DASK_DISTRIBUTED__WORKER__DAEMON=False (twinguard's own clusters do)",
        )
    ctx = mp.get_context("fork")
    reader, writer = ctx.Pipe(duplex=False)
    # not a daemon: the work may start children of its own (multi() under its time limit)
    proc = ctx.Process(target=_child, args=(os.getpid(), writer, fn, args, kwargs), daemon=False)
    t0 = time.monotonic()
    proc.start()
    writer.close()
    pid = proc.pid
    assert pid is not None  # start() gave the child its pid
    base = _own_memory(pid)  # the parent's heap, shared until written: counted once, here
    doing, outcome, eof = what, None, False
    try:
        while outcome is None:
            if reader.poll(0.05):
                try:
                    kind, value = reader.recv()
                except (EOFError, OSError):
                    eof = True
                    break
                if kind == "stage":
                    doing = value
                else:
                    outcome = (kind, value)
                continue
            if not proc.is_alive() and not reader.poll(0):
                break
            if seconds is not None and time.monotonic() - t0 > seconds:
                raise LimitError(
                    f"{what} did not finish within {seconds:g} s (stopped while {doing})",
                    file=file,
                    hint="raise --time-limit, or check a smaller model",
                )
            if memory is not None and _own_memory(pid) - base > memory:
                raise LimitError(
                    f"{what} needed more than {memory / 2**20:.0f} MB (stopped while {doing})",
                    file=file,
                    hint=memory_hint or "check a smaller model",
                )
    finally:
        if eof and proc.is_alive():
            proc.join(2.0)  # the child closed its end: let it finish dying, to name how
        if proc.is_alive():
            proc.kill()
        proc.join()
        reader.close()
    if outcome is None:
        reason = _signal_name(proc.exitcode)
        raise Crashed(
            f"Storm crashed ({reason}) while {doing}",
            reason=reason,
            file=file,
            hint="Storm cannot process this file -- a division by zero or an expression nested "
            "too deeply are known causes; fix the file",
        )
    kind, value = outcome
    if kind == "ok":
        return value
    if kind == "error":
        raise value
    raise RuntimeError(value)


def run_with_timeout(fn: Callable[..., T], *args: Any, seconds: float, what: str, **kwargs: Any) -> T:
    """Run a Storm call that may not terminate (multi()) under a time limit; TimeoutError past it,
    StormFailure if it fails."""
    try:
        return run_isolated(fn, *args, what=what, seconds=seconds, **kwargs)
    except LimitError as e:
        raise TimeoutError(str(e.message)) from None
    except Crashed as e:
        raise StormFailure(f"Storm failed while {what}: the child died ({e.reason})") from None
    except RuntimeError as e:
        raise StormFailure(f"Storm failed while {what}: {e}") from None
