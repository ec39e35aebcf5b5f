"""Writing output files: never through a symbolic link, never half a file, never over a folder
twinguard did not write.

* :func:`write_text` / :func:`write_bytes` -- refuse a target that is a symbolic link, or whose
  folder path goes through one; write a temporary file in the target's folder, flush and fsync it,
  then rename it over the target (``os.replace``): a reader sees the old file or the new one, never
  half of either, and a crash leaves no partial target (at most a hidden ``.NAME.*.tmp`` file).
  Missing folders are created. Text is written as given (no newline translation).
* :func:`open_append` -- the append-only mission log: opened with ``O_APPEND | O_NOFOLLOW``, so a
  symbolic link in its place is refused instead of followed.
* :func:`prepare_run_folder` -- the output folder of one run: created when missing; an existing,
  non-empty folder must be a twinguard run folder of an accepted kind (its ``.twinguard`` marker,
  or -- for folders written before the marker existed -- the run's own document), unless ``force``.
  New and empty folders are marked ``.twinguard`` (``{"kind": ..., "version": ...}``).
* :func:`is_generated` -- does an existing file start with twinguard's ``// twinguard:`` line
  (what ``generate`` checks before it replaces ``NAME.prism`` / ``NAME.props``)?

Symbolic links: the target itself may never be one. Every existing component of the path *as
given* is checked too (for a relative path: the components below the current folder; the current
folder's own ancestors are the user's choice). One exception, for a user other than root: a folder
component that is a link only root could have made (owned by root, in a root-owned folder no one
else may write: ``/tmp`` and ``/var`` on macOS, ``/home`` on Fedora Silverblue) is the system's,
not planted, and is followed. Run as root, twinguard follows no link at all (give the real path).

Pure standard library; imports only :mod:`twinguard.verifier.core`.
"""

from __future__ import annotations

import errno
import json
import os
import secrets
import stat
from collections.abc import Iterable
from pathlib import Path
from typing import IO, TypeAlias

from . import schemas
from .errors import UsageError
from .jsonread import loads
from .missionlog import is_mission_log
from .runs import version

MARKER = ".twinguard"  # the marker file of a folder twinguard owns
LOCK = ".twinguard.lock"  # the lock file of a folder a run is writing into (twinguard.verifier.core.locks)
GENERATED = "// twinguard:"  # the first line of every PRISM/property file twinguard renders
LEGACY_PROPS = "// best achievable safety: reach the goal without crashing"  # .props before the marker line

StrPath: TypeAlias = "str | os.PathLike[str]"  # a path as the public functions take it

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
_DIRECTORY = getattr(os, "O_DIRECTORY", 0)
# renameat/openat/unlinkat (os.replace takes dir_fd where os.rename does)
_DIR_FD = bool(_DIRECTORY) and {os.open, os.rename, os.unlink} <= os.supports_dir_fd

__all__ = [
    "MARKER",
    "LOCK",
    "write_text",
    "write_bytes",
    "open_append",
    "prepare_run_folder",
    "read_marker",
    "is_generated",
    "check_no_symlink",
]


# --------------------------------------------------------------------------------------------
# symbolic links


def check_no_symlink(path: StrPath, *, what: str = "write", component: bool = False) -> Path:
    """``path`` as a Path; a UsageError naming it when it is a symbolic link or an existing
    component of its folder path is one (see the module docstring for root's links; ``component``:
    ``path`` is itself the folder of a file to write, so root's links count for it too)."""
    path = Path(path)
    link = _symlink_in(path, component)
    if link is None:
        return path
    if link == path:
        raise UsageError(
            f"refusing to {what} {path}: it is a symbolic link",
            hint="remove the link, or choose a path that is not one",
        )
    raise UsageError(
        f"refusing to {what} {path}: {link} is a symbolic link",
        hint="give the real folder (without the link), or remove the link",
    )


def _symlink_in(path: Path, component: bool = False) -> Path | None:
    """The first symbolic link among ``path`` and its existing parents (as given), or None."""
    for i, p in enumerate((path, *path.parents)):
        if str(p) in (".", "") or p == Path(p.anchor):
            continue
        try:
            st = os.lstat(p)
        except (FileNotFoundError, NotADirectoryError):
            continue  # not there (yet): nothing to follow
        except OSError as e:
            raise UsageError(f"cannot check {p}: {e.strerror or e}") from None
        if stat.S_ISLNK(st.st_mode) and not ((i > 0 or component) and _system_link(p, st)):
            return p
    return None


def _system_link(p: Path, st: os.stat_result) -> bool:
    """A link only root could have made -- owned by root, in a folder owned by root that no one
    else may write -- seen by a user who is not root (to root, every link it made is root's)."""
    geteuid = getattr(os, "geteuid", None)
    if st.st_uid != 0 or geteuid is None or geteuid() == 0:
        return False
    try:
        d = os.lstat(p.parent)
    except OSError:
        return False
    return stat.S_ISDIR(d.st_mode) and d.st_uid == 0 and not d.st_mode & 0o022


def _folder(path: Path, what: str, component: bool = True) -> Path:
    """The folder ``path`` (created when missing), checked for symbolic links."""
    check_no_symlink(path, what=what, component=component)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise UsageError(f"cannot {what} {path}: it exists and is not a folder") from None
    except OSError as e:
        raise UsageError(f"cannot create the folder {path}: {e.strerror or e}") from None
    check_no_symlink(path, what=what, component=component)  # made by someone else meanwhile?
    return path


# --------------------------------------------------------------------------------------------
# atomic writes


def write_text(path: StrPath, text: str, *, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (no newline translation); see :func:`write_bytes`."""
    return write_bytes(path, text.encode(encoding))


def write_bytes(path: StrPath, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically: a temporary file beside it, flushed and fsynced, then
    renamed over it. Refuses (UsageError naming the path) a target that is a symbolic link or whose
    folder path goes through one; creates missing folders; returns ``path`` as a Path."""
    path = check_no_symlink(path)
    if not path.name or path.name in (".", ".."):
        raise UsageError(f"cannot write {path}: not a file name")
    folder = _folder(path.parent, "write into")
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        st = None
    except OSError as e:
        raise UsageError(f"cannot write {path}: {e.strerror or e}") from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        kind = (
            "a symbolic link"
            if stat.S_ISLNK(st.st_mode)
            else "a folder"
            if stat.S_ISDIR(st.st_mode)
            else "not a regular file"
        )
        raise UsageError(f"refusing to write {path}: it is {kind}", hint="choose another path")
    mode = stat.S_IMODE(st.st_mode) if st is not None else None  # replacing keeps the permissions
    try:
        if _DIR_FD:
            _replace_in(folder, path.name, data, mode)
        else:  # no dir_fd (Windows): the same steps by path
            _replace_by_path(path, data, mode)
    except OSError as e:
        raise UsageError(f"cannot write {path}: {e.strerror or e}") from None
    return path


def _temp_name(name: str) -> str:
    return f".{name[:200]}.{secrets.token_hex(6)}.tmp"


def _write_all(fd: int, data: bytes, mode: int | None) -> None:
    if mode is not None and hasattr(os, "fchmod"):
        os.fchmod(fd, mode)
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]
    os.fsync(fd)


def _replace_in(folder: Path, name: str, data: bytes, mode: int | None) -> None:
    """Temp file + fsync + rename, all relative to one open handle of ``folder``: the temporary
    file and the target stay in the same folder even if a path component changes meanwhile."""
    dfd = os.open(folder, os.O_RDONLY | _DIRECTORY | _CLOEXEC)
    try:
        tmp, fd = _create_temp(name, dir_fd=dfd)
        try:
            try:
                _write_all(fd, data, mode)
            finally:
                os.close(fd)
            os.replace(tmp, name, src_dir_fd=dfd, dst_dir_fd=dfd)
        except BaseException:
            try:
                os.unlink(tmp, dir_fd=dfd)
            except OSError:
                pass
            raise
        try:
            os.fsync(dfd)  # the rename itself survives a crash
        except OSError:
            pass  # (some file systems cannot fsync a folder)
    finally:
        os.close(dfd)


def _replace_by_path(path: Path, data: bytes, mode: int | None) -> None:
    tmp, fd = _create_temp(path.name, folder=path.parent)
    try:
        try:
            _write_all(fd, data, mode)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _create_temp(name: str, *, dir_fd: int | None = None, folder: Path | None = None) -> tuple[str, int]:
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC | getattr(os, "O_BINARY", 0)
    for _ in range(100):
        tmp = _temp_name(name)
        try:
            if dir_fd is not None:
                return tmp, os.open(tmp, flags, 0o666, dir_fd=dir_fd)
            if folder is None:
                raise TypeError("_create_temp: give a folder or a dir_fd")
            tmp = str(folder / tmp)
            return tmp, os.open(tmp, flags, 0o666)
        except FileExistsError:
            continue
    raise OSError(errno.EEXIST, "no free temporary file name")


# --------------------------------------------------------------------------------------------
# the append-only log


def open_append(path: StrPath) -> IO[str]:
    """``path`` opened for appending UTF-8 text (created 0644 when missing), never through a
    symbolic link: O_WRONLY | O_APPEND | O_CREAT | O_NOFOLLOW | O_CLOEXEC. A link, a link in its
    folder path or anything but a regular file is refused with a UsageError."""
    path = check_no_symlink(path, what="append to")
    _folder(path.parent, "write into")
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        st = None
    except OSError as e:
        raise UsageError(f"cannot open {path}: {e.strerror or e}") from None
    if st is not None and not stat.S_ISREG(st.st_mode):  # a FIFO would block, a device is no log
        raise UsageError(f"refusing to append to {path}: it is not a regular file", hint="choose another path")
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | _NOFOLLOW | _CLOEXEC, 0o644)
    except OSError as e:
        if e.errno in (errno.ELOOP, errno.EMLINK):  # EMLINK: FreeBSD's O_NOFOLLOW answer
            raise UsageError(
                f"refusing to append to {path}: it is a symbolic link",
                hint="remove the link, or choose a path that is not one",
            ) from None
        raise UsageError(f"cannot open {path}: {e.strerror or e}") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise UsageError(f"refusing to append to {path}: it is not a regular file", hint="choose another path")
        return os.fdopen(fd, "a", encoding="utf-8", newline="\n")
    except BaseException:
        os.close(fd)
        raise


# --------------------------------------------------------------------------------------------
# run folders


def read_marker(folder: StrPath) -> dict | None:
    """The ``.twinguard`` marker of ``folder`` (``{"kind": ..., "version": ...}``), or None when it
    has none, it is not a regular file (a link counts as none) or it does not hold a marker."""
    p = Path(folder) / MARKER
    try:
        if not stat.S_ISREG(os.lstat(p).st_mode):
            return None
        doc = loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    return doc if isinstance(doc, dict) and isinstance(doc.get("kind"), str) else None


def prepare_run_folder(
    path: StrPath, kind: str | Iterable[str], *, force: bool = False, inputs: Iterable[StrPath | None] = ()
) -> Path:
    """Prepare the output folder of a run of ``kind`` ("verify", "monitor", "campaign", "predict",
    ...; or several kinds, the first naming a new folder's kind) and return it as a Path.

    * missing: created (no symbolic link in its path) and marked ``.twinguard`` with the first kind;
    * empty: marked the same way;
    * a twinguard folder of an accepted kind (its marker; or, written before markers, the run's
      own document: report.json, a mission log, campaign.json, prediction.json): used as it is;
    * anything else: a UsageError ("FOLDER is not empty and was not written by `twinguard KIND`"),
      unless ``force`` -- then the folder is used but not marked (it is still not twinguard's).
    The command's own ``inputs`` (its scenario or model, an observation stream) may lie in the
    folder: a folder holding only them counts as empty.

    Files are written into it with :func:`write_text` / :func:`write_bytes` in every case: atomically
    and never through a symbolic link. ``kind=("predict", "monitor")`` lets ``predict --out`` add a
    prediction to a mission's folder."""
    kinds = (kind,) if isinstance(kind, str) else tuple(kind)
    if not kinds or not all(isinstance(k, str) and k for k in kinds):
        raise ValueError(f"prepare_run_folder needs one or more kinds, got {kind!r}")
    path = check_no_symlink(path, what="write into")
    if path.exists() and not path.is_dir():
        raise UsageError(f"{path} is not a folder", hint="give a folder for the run's files")
    if not path.exists():
        _folder(path, "create", component=False)
        _mark(path, kinds[0])
        return path
    own_inputs = {Path(i).name for i in inputs if i is not None and Path(i).resolve().parent == path.resolve()}
    own_inputs.add(LOCK)  # the lock of the run about to write (or of a killed one): no content
    try:
        with os.scandir(path) as it:
            empty = all(entry.name in own_inputs for entry in it)
    except OSError as e:
        raise UsageError(f"cannot read the folder {path}: {e.strerror or e}") from None
    if empty:
        _mark(path, kinds[0])
        return path
    marker = read_marker(path)
    own = marker["kind"] if marker else None
    if own in kinds:
        return path
    if own is None:
        legacy = next((k for k in kinds if _legacy_run(path, k)), None)
        if legacy is not None:
            _mark(path, legacy)
            return path
    if force:
        return path
    held = f" (it holds a `twinguard {own}` run)" if own else ""
    raise UsageError(
        f"{path} is not empty and was not written by `twinguard {kinds[0]}`{held}",
        hint="choose an empty folder, or pass --force to write into it anyway",
    )


def _mark(folder: Path, kind: str) -> None:
    write_text(folder / MARKER, json.dumps({"kind": kind, "version": version()}) + "\n")


def _legacy_run(folder: Path, kind: str) -> bool:
    """Does ``folder`` (without a marker) hold the document a run of ``kind`` writes?"""

    def schema_of(name: str):
        p = folder / name
        try:
            if not stat.S_ISREG(os.lstat(p).st_mode):
                return None
            doc = loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError, RecursionError):
            return None
        return doc.get("schema") if isinstance(doc, dict) else None

    def logs(pattern: str) -> bool:
        return any(not p.is_symlink() and p.is_file() and is_mission_log(p) for p in folder.glob(pattern))

    if kind == "verify":
        return schema_of("report.json") == schemas.REPORT
    if kind == "monitor":
        return logs("*.jsonl")
    if kind == "campaign":
        return (folder / "campaign.json").is_file() or logs("mission-seed*.jsonl")
    if kind == "predict":
        return schema_of("prediction.json") == schemas.PREDICTION
    return False


# The name the issue gave the function. Not exported from twinguard.verifier.core, where ``run_folder`` is
# the default folder *name* of a run (twinguard.verifier.core.runs.run_folder): prefer prepare_run_folder.
run_folder = prepare_run_folder


# --------------------------------------------------------------------------------------------
# generated files


def is_generated(path: StrPath) -> bool:
    """Does the existing file ``path`` start with twinguard's ``// twinguard:`` line (or a property
    file's first line from before that line existed)?"""
    try:
        with open(path, "rb") as f:
            first = f.readline(4096)
    except OSError:
        return False
    line = first.decode("utf-8", "replace").rstrip("\r\n")
    return line.startswith(GENERATED) or line == LEGACY_PROPS
