"""One writer per run folder: :func:`hold` takes an exclusive lock on a folder for the whole of a run
(a mission, a campaign, a sweep, a verify, ...), and a second process that would write into it --
``monitor --resume`` while the first monitor still flies, a second ``monitor -o SAME``, a second
campaign into one folder -- is refused at once with :class:`~.errors.InUseError` (exit 2) naming the
process that holds it, instead of both appending to one log.

The lock is ``flock(LOCK_EX | LOCK_NB)`` on the folder's lock file (:data:`~.files.LOCK`). The
kernel releases it when its holder ends, however it ends (kill -9 included), so there are no stale
locks: a lock file a killed run left behind is simply taken over. The holder writes its PID, its
command line and since when into the file, for the refusal to name; it removes the file when it
lets go. A lock taken on a file that its holder removed meanwhile is taken again on the new one
(the file's identity is checked after the lock), so two processes never both hold a folder.

Within one process the lock is re-entrant (a command holds its run folder, and the library call it
makes, :meth:`Mission.run`, takes it again), and it is not inherited: a forked child (the engine's
helper processes, Storm's isolated calls) closes its copies at once, so a child that outlives its
parent by a moment does not keep the folder locked. Without ``fcntl`` (Windows) folders are not
locked.

Pure standard library; imports only :mod:`twinguard.verifier.core`.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shlex
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from .errors import InUseError, UsageError
from .files import LOCK, check_no_symlink
from .jsonread import loads
from .runs import now

try:
    import fcntl
except ImportError:  # Windows: no flock
    fcntl = None  # type: ignore[assignment]

__all__ = ["hold", "holder_of"]

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)


@dataclass
class _Held:
    fd: int
    path: Path
    count: int = 1


_held: dict[str, _Held] = {}  # the folder's real path -> its lock, held by this process
_mutex = threading.Lock()


@contextlib.contextmanager
def hold(folder) -> Iterator[Path]:
    """Hold the run folder ``folder`` (created when missing) for the length of the ``with`` block;
    an :class:`InUseError` naming the holder when another process holds it."""
    folder = Path(folder)
    key = _acquire(folder)
    try:
        yield folder
    finally:
        _release(key)


def holder_of(folder) -> dict | None:
    """What the lock file of ``folder`` says of its holder (``pid``, ``command``, ``since``), or
    None. (It may name a process that has ended: only the lock itself says whether it is held.)"""
    try:
        fd = os.open(Path(folder) / LOCK, os.O_RDONLY | _NOFOLLOW | _CLOEXEC)
    except OSError:
        return None
    try:
        return _read_holder(fd)
    finally:
        os.close(fd)


def _acquire(folder: Path) -> str | None:
    if fcntl is None:
        return None
    check_no_symlink(folder, what="write into", component=True)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"cannot create the folder {folder}: {e.strerror or e}") from None
    key = os.path.realpath(folder)
    with _mutex:
        if key in _held:
            _held[key].count += 1
            return key
        _held[key] = _Held(_take(folder / LOCK, folder), folder / LOCK)
    return key


def _take(path: Path, folder: Path) -> int:
    for _ in range(100):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | _NOFOLLOW | _CLOEXEC, 0o644)
        except OSError as e:
            if e.errno in (errno.ELOOP, errno.EMLINK):
                raise UsageError(f"refusing to lock {folder}: {path.name} is a symbolic link") from None
            raise UsageError(f"cannot lock {folder}: {e.strerror or e}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            holder = _read_holder(fd) if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN) else None
            os.close(fd)
            if e.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise UsageError(f"cannot lock {folder}: {e.strerror or e}") from None
            raise _in_use(folder, holder) from None
        if _same_file(fd, path):
            _write_holder(fd)
            return fd
        os.close(fd)  # its holder removed the file as we opened it: lock the one there now
    raise UsageError(f"cannot lock {folder}: its lock file keeps changing")


def _release(key: str | None) -> None:
    if key is None:
        return
    with _mutex:
        held = _held[key]
        held.count -= 1
        if held.count:
            return
        del _held[key]
    try:
        if _same_file(held.fd, held.path):
            os.unlink(held.path)  # (still locked: whoever opens it now finds it gone, and retries)
    except OSError:
        pass  # the folder was removed with the run, or cannot be written: the lock still ends here
    os.close(held.fd)


def _same_file(fd: int, path: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(path, follow_symlinks=False)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _command() -> str:
    argv = list(sys.argv) or ["python"]
    name = Path(argv[0]).name
    if name == "__main__.py":  # python -m twinguard
        name = Path(argv[0]).parent.name
    return shlex.join([name, *argv[1:]])


def _write_holder(fd: int) -> None:
    doc = {"pid": os.getpid(), "command": _command(), "since": now()}
    data = (json.dumps(doc) + "\n").encode("utf-8", "backslashreplace")
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, data, 0)
    except OSError:
        pass  # the lock holds without its note


def _read_holder(fd: int) -> dict | None:
    try:
        doc = loads(os.pread(fd, 8192, 0).decode("utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    return doc if isinstance(doc, dict) else None


def _in_use(folder: Path, holder: dict | None) -> InUseError:
    note = holder or {}
    pid, command, since = note.get("pid"), note.get("command"), note.get("since")
    if isinstance(pid, int) and not isinstance(pid, bool):
        who = f"process {pid}"
        if isinstance(command, str) and command:
            who += f" (`{command[:300]}`" + (f", since {since})" if isinstance(since, str) else ")")
        stop = f"wait for it to end, or stop it (kill {pid})"
    else:
        who, stop = "another process", "wait for it to end"
    return InUseError(
        f"{folder} is in use: {who} is writing into it",
        hint=f"{stop}; two runs writing into one folder would corrupt its files",
    )


def _forget_in_child() -> None:
    """After a fork, in the child: the locks are the parent's. Closing the child's copies leaves
    them held by the parent alone (a lock lasts while any copy of its descriptor is open)."""
    global _mutex
    _mutex = threading.Lock()
    for held in _held.values():
        try:
            os.close(held.fd)
        except OSError:
            pass
    _held.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_in_child)
