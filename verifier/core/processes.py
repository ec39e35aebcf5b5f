"""Processes of twinguard's own: the rule for when a process may fork a child that runs Python
beside it (:func:`may_fork`), a forked child that dies with its parent (:func:`die_with_parent`),
and helper processes: forked copies of this process that run one function on requests while the
parent goes on -- the monitor's engine solves there the estimate a mission is about to reach, on
the other cores, while the parent solves the current one.

A helper is forked after the models are built, so it holds them already (copy on write) and a
request carries only the function's small arguments. Its answer is the function's value, computed
by the same code on the same inputs as the parent would: a result taken from a helper is the one
the parent would have computed itself, to the last bit. Anything that goes wrong in a helper (an
exception, its death) only loses the head start: :meth:`Helpers.take` answers None and the parent
computes the value itself, reporting any error the usual way.

Only a process without other Python threads forks helpers (a Dask worker runs tasks in threads, and
a thread holding a lock at the fork would leave the child waiting on it for ever), and only where
there is a second core to run them on.
"""

from __future__ import annotations

import ctypes
import faulthandler
import multiprocessing as mp
import os
import signal
import threading
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any

_PR_SET_PDEATHSIG = 1


def may_fork() -> bool:
    """Whether this process may fork a child that goes on running Python (and Storm) beside it: no
    Python thread but this one -- another could hold a lock at the fork (the import lock, a logging
    handler's, a Dask worker's) that the child would then wait on for ever -- and not a daemonic
    process, which may have no children. Threads that run no Python (OpenBLAS's pool) do not count:
    OpenBLAS sets its pool up again in a forked child."""
    return threading.active_count() == 1 and not mp.current_process().daemon


def die_with_parent(parent: int) -> None:
    """Let the kernel kill this child when the thread that forked it ends (Linux's parent-death
    signal): the parent enforces the time and memory limits, so a child whose parent was killed
    (kill -9, a Dask worker torn down) would otherwise run Storm on, unwatched, for ever. The forking
    thread waits in run_isolated for as long as the child lives, so it never ends first by itself."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: no parent-death signal, the limits still hold
        return
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)


def can_fork_helpers() -> bool:
    """Whether this process may fork helpers: where it :func:`may_fork`, and has a second core."""
    return may_fork() and (os.cpu_count() or 1) > 1


def _serve(parent: int, conn, fn: Callable) -> None:
    die_with_parent(parent)
    faulthandler.disable()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's (its helpers die with it)
    while True:
        try:
            key, args = conn.recv()
        except (EOFError, OSError):
            os._exit(0)
        try:
            out = (True, fn(*args))
        except BaseException as e:
            out = (False, f"{type(e).__name__}: {e}")
        try:
            conn.send((key, out))
        except (OSError, ValueError):
            os._exit(0)


@dataclass
class _Helper:
    proc: Any
    conn: Any
    key: Hashable | None = None  # the request it is working on (None: idle)


@dataclass
class Helpers:
    """Up to ``count`` helper processes running ``fn``, forked at the first :meth:`submit`."""

    fn: Callable | None
    count: int
    _helpers: list[_Helper] = field(default_factory=list)
    _ready: dict = field(default_factory=dict)  # answers that arrived, by key
    _forked: bool = False
    _closed: bool = False

    def submit(self, key: Hashable, *args) -> bool:
        """Start ``fn(*args)`` for ``key`` on an idle helper; False when none is idle (or none can
        be forked). A key already submitted is not submitted again."""
        if self._closed:
            return False
        if not self._forked:
            self._forked = True
            self._start()
        self._collect()
        if key in self._ready or any(h.key == key for h in self._helpers):
            return True
        for h in self._helpers:
            if h.key is None:
                try:
                    h.conn.send((key, args))
                except (OSError, ValueError):
                    self._drop(h)
                    return False
                h.key = key
                return True
        return False

    def take(self, key: Hashable):
        """``fn``'s value for ``key``, waiting for it; None when ``key`` was not submitted or its
        helper failed (the caller then computes it itself)."""
        if key in self._ready:
            return self._ready.pop(key)
        for h in self._helpers:
            if h.key == key:
                self._receive(h)
                return self._ready.pop(key, None)
        return None

    def cpu_seconds(self) -> float:
        """The CPU time the living helpers have used (user + system)."""
        tick = os.sysconf("SC_CLK_TCK")
        total = 0.0
        for h in self._helpers:
            try:
                with open(f"/proc/{h.proc.pid}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                total += (int(fields[11]) + int(fields[12])) / tick
            except (OSError, ValueError, IndexError):
                pass
        return total

    def close(self) -> None:
        self._closed = True
        for h in list(self._helpers):
            self._drop(h)

    def _start(self) -> None:
        """Fork the helpers, once (those that die are not replaced)."""
        if not can_fork_helpers():
            self._closed = True
            return
        ctx = mp.get_context("fork")
        for _ in range(self.count):
            mine, theirs = ctx.Pipe(duplex=True)
            proc = ctx.Process(target=_serve, args=(os.getpid(), theirs, self.fn), daemon=True)
            try:
                proc.start()
            except OSError:
                break
            theirs.close()
            self._helpers.append(_Helper(proc, mine))
        self.fn = None  # the helpers have it; holding it here could keep its owner alive

    def _collect(self) -> None:
        """Keep the answers that have arrived (their helpers are idle again); of those nobody took,
        only the newest few."""
        for h in list(self._helpers):
            if h.key is not None and h.conn.poll(0):
                self._receive(h)
        while len(self._ready) > 2 * self.count:
            self._ready.pop(next(iter(self._ready)))

    def _receive(self, h: _Helper) -> None:
        """Wait for h's answer: kept under its key if it is a value; h is idle after (or gone)."""
        try:
            got, (ok, value) = h.conn.recv()
        except (EOFError, OSError, ValueError):
            self._drop(h)
            return
        if ok and got == h.key:
            self._ready[got] = value
        h.key = None

    def _drop(self, h: _Helper) -> None:
        self._helpers.remove(h)
        try:
            h.conn.close()
        finally:
            if h.proc.is_alive():
                h.proc.kill()
            h.proc.join(1.0)
