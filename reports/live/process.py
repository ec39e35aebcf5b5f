"""The live page beside a running mission: a server in a process of its own.

The monitor stays single-threaded -- its engine forks helper processes, which only a process without
other Python threads may do (:func:`twinguard.verifier.core.processes.may_fork`) -- so the server's
threads run in a child: forked before the model is built (spawned afresh where this process may not
fork). The child binds, reports its real port back through a pipe, and serves the run folder: what
the page shows is read from the mission log as the monitor writes it, never from the monitor's
memory. It dies with its parent (the kernel's parent-death signal), ignores Ctrl-C (its parent
stops it), and on :meth:`LiveServer.stop` lets its streams send what the log holds, then closes the
port and exits.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twinguard.verifier.core.errors import TwinguardError, UsageError
from twinguard.verifier.core.processes import die_with_parent, may_fork

from .address import Address
from .server import bind, serve
from .site import open_site

START_SECONDS = 30.0  # how long the parent waits for the child to listen
STOP_SECONDS = 5.0  # how long it waits for the child to end before killing it


@dataclass
class LiveServer:
    """The running server: its process, the address it listens on (the real port) and its URL."""

    process: Any
    address: Address

    @property
    def url(self) -> str:
        return self.address.url()

    @property
    def pid(self) -> int:
        return int(self.process.pid)

    def stop(self) -> None:
        """End the server (SIGTERM to its PID, SIGKILL if it does not end in time)."""
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(STOP_SECONDS)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(STOP_SECONDS)


def start(folder: Path, address: Address, *, log: Path | None = None) -> LiveServer:
    """Start the server of ``folder`` (``log``: the mission's log, which may not exist yet) in a
    child process; returns once it listens. A port in use is a UsageError (exit 2)."""
    ctx: Any = mp.get_context("fork" if may_fork() else "spawn")
    mine, theirs = ctx.Pipe(duplex=False)
    args = (os.getpid(), theirs, str(folder), str(log) if log is not None else None, address.host, address.port)
    proc = ctx.Process(target=_child, args=args, name="twinguard-live", daemon=True)
    proc.start()
    theirs.close()
    try:
        ready = mine.poll(START_SECONDS)
        said = mine.recv() if ready else None
    except (EOFError, OSError):
        said = None
    finally:
        mine.close()
    if not isinstance(said, tuple) or said[0] != "ready":
        server = LiveServer(proc, address)
        server.stop()
        if isinstance(said, tuple) and said[0] == "error":
            raise UsageError(said[1])
        raise UsageError("the live page's server did not start", hint="run without --serve")
    return LiveServer(proc, Address(address.host, int(said[1])))


def _child(parent: int, conn, folder: str, log: str | None, host: str, port: int) -> None:
    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it stops this process
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    null = os.open(os.devnull, os.O_RDWR)
    for fd in (0, 1):  # the mission's stdin (observations) and stdout (results) are not the server's
        os.dup2(null, fd)
    try:
        site = open_site(Path(folder), Path(log) if log else None)
        server = bind(site, Address(host, port), stop)
    except TwinguardError as e:
        conn.send(("error", str(e)))
        conn.close()
        os._exit(2)
    conn.send(("ready", server.server_port))
    conn.close()
    try:
        serve(server, stop)
    finally:
        os._exit(0)
