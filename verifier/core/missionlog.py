"""Reading a mission log (``twinguard.mission-log/2``): the monitor resumes from it, the reports
draw it. Writing belongs to the monitor alone (twinguard.verifier.monitor), through :func:`chained`.

The log is append-only JSON lines: a header, one record per step (t = 0, 1, ...), and a summary.
Every record ends with a newline that is written and fsynced with it, so a last line without one
was cut short by a kill, whatever it holds.

The log is evidence, so it is tamper-evident: every record carries ``prev``, the hash of the record
before it (the header: 64 zeros), and ``hash``, the SHA-256 of its own canonical JSON (sorted keys,
without ``hash``). Editing, removing, inserting or reordering a record breaks the chain at that
line. (It is a checksum chain, not a signature: whoever rewrites every hash after an edit is not
detected by the chain -- the monitor also recomputes what it can when it resumes.) Logs of schema
``/1`` have no chain: they can be shown, with a note, but not resumed.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from . import schemas
from .errors import LogError
from .jsonread import LineTooLong, lines, loads, not_json
from .options import MAX_LOG_LINE

VOLATILE = ("time", "timings", "created")  # wall-clock fields: differ between identical runs
CHAIN = ("prev", "hash")  # the hash chain (it covers the wall-clock fields too)
GENESIS = "0" * 64  # the header's ``prev``
APPEND_ONLY = "the log is append-only: restore it or start a new one"


def record_hash(rec: dict) -> str:
    """SHA-256 of a record's canonical JSON: sorted keys, no spaces, without ``hash`` and ``_line``."""
    body = {k: v for k, v in rec.items() if k not in ("hash", "_line")}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def chained(rec: dict, prev: str) -> dict:
    """``rec`` with its place in the chain: ``prev`` and its own ``hash`` (``rec`` must be strict
    JSON already: no NaN or infinity)."""
    out = {**rec, "prev": prev}
    out["hash"] = record_hash(out)
    return out


def check_link(rec: dict, prev: str, path: Path) -> str:
    """Check that ``rec`` (read from line ``rec["_line"]``) follows the record whose hash is ``prev``
    and is unchanged since it was written; its own hash. The one rule of the chain, for reading a
    whole log and for following one as it is written."""
    n = rec["_line"]
    if rec.get("prev") != prev:
        raise LogError(
            f"line {n} does not follow the line before it: a record was removed, inserted or "
            f"moved (the hash chain breaks here)",
            file=str(path),
            line=n,
            hint="the log is evidence: restore the original, or start a new mission",
        )
    try:
        own = record_hash(rec)
    except ValueError:
        own = None
    if rec.get("hash") != own:
        raise LogError(
            f"line {n} was changed after it was written (its hash does not match its content)",
            file=str(path),
            line=n,
            hint="the log is evidence: restore the original, or start a new mission",
        )
    return rec["hash"]


def _check_chain(records: list[dict], path: Path) -> None:
    prev = GENESIS
    for rec in records:
        prev = check_link(rec, prev, path)


def parse_record(line: bytes, n: int, path: Path) -> dict:
    """Line ``n`` of a mission log (without its newline) as a record carrying ``_line``; a line that
    is not a UTF-8 JSON object with a ``kind`` is an error naming the line."""
    try:
        rec = loads(line.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise LogError(
            f"line {n} is not UTF-8 text (byte {e.start + 1})",
            file=str(path),
            line=n,
            hint=APPEND_ONLY,
        ) from None
    except RecursionError:
        raise LogError(f"line {n} is JSON nested too deeply", file=str(path), line=n) from None
    except ValueError as e:
        raise LogError(
            f"line {n} is {not_json(e)}",
            file=str(path),
            line=n,
            hint=APPEND_ONLY,
        ) from None
    if not isinstance(rec, dict) or "kind" not in rec:
        raise LogError(f"line {n} is not a mission-log record", file=str(path), line=n)
    rec["_line"] = n
    return rec


def check_schema(header: dict, path: Path) -> bool:
    """Whether the log whose first record is ``header`` carries the hash chain (schema /2; /1 has
    none); an error if it is not a mission log's header."""
    if header.get("kind") != "header":
        raise LogError(
            "the log has no header line", file=str(path), line=1, hint="resume only logs written by `twinguard monitor`"
        )
    if header.get("schema") == schemas.MISSION_LOG:
        return True
    if header.get("schema") == schemas.MISSION_LOG_1:
        return False
    raise LogError(f"unknown log schema {header.get('schema')!r}", file=str(path), line=1)


def read_log(path: Path, *, repair: bool = True) -> tuple[dict, list[dict], dict | None, list[str]]:
    """(header, step records, summary or None, notes). A last line cut short by a kill was never a
    complete record: it is skipped and noted. Reading never changes the file: a resume that goes
    on drops the cut line itself (:func:`drop_incomplete_tail`) once every check has passed, so a
    refused resume leaves the log as it was. ``repair``: the note says the line will be dropped
    (resuming) rather than that it is not shown (reading a stored run). Any other bad line is an
    error naming its line. Records carry their line number as ``_line`` (:func:`strip_internal`
    removes it)."""
    path = Path(path)
    notes: list[str] = []
    complete, tail = _complete_lines(path)
    if tail and not repair:
        notes.append(f"the last line of {path.name} is incomplete (a write cut short) and is not shown")
    elif tail:
        notes.append(f"dropped an incomplete last line of {path} (a write cut short); the step is recomputed")
    records = [parse_record(line, n, path) for n, line in enumerate(complete, start=1)]
    if not records:
        raise LogError(
            "the log has no header line", file=str(path), line=1, hint="resume only logs written by `twinguard monitor`"
        )
    header = records[0]
    if check_schema(header, path):
        _check_chain(records, path)
    else:
        notes.append(
            f"{path.name} was written by an older twinguard without a hash chain: its records cannot be checked"
        )
    shape = LogShape(path)
    for rec in records[1:]:
        shape.add(rec)
    steps = [r for r in records[1:] if r["kind"] == "step"]
    return header, steps, shape.summary, notes


KINDS = ("header", "step", "summary")
SHAPE = "a mission log is a header, steps t = 0, 1, ... and one summary at the end"
FLYING = "flying"  # the one status after which the mission goes on (goal, crash, done, steps_exhausted end it)


class LogShape:
    """The order a monitor writes records in, and nothing else: after the header, steps t = 0, 1, ...
    of which only the last may end the mission, then at most one summary, written once the mission
    has ended and followed by nothing. Fed the records after the header one by one (:meth:`add`),
    by every reader of a log -- a resume, a report, a campaign, the live page's follower -- so an
    impossible log (re-hashed, say) is refused alike by all, naming its line."""

    def __init__(self, path: Path):
        self.path = path
        self.last: dict | None = None  # the last step
        self.summary: dict | None = None
        self.steps = 0

    def add(self, rec: dict) -> None:
        """Check the next record (read from line ``rec["_line"]``); a LogError if it cannot come here."""
        kind, last = rec["kind"], self.last
        if kind not in KINDS:
            raise self._refuse(rec, f"unknown record kind {kind!r} (records are {', '.join(KINDS)})")
        if self.summary is not None:
            line = self.summary["_line"]
            raise self._refuse(rec, f"a {kind} record after the summary on line {line}: the mission was over")
        if kind == "header":
            raise self._refuse(rec, "a second header (the log's header is line 1)")
        if kind == "summary":
            if last is None:
                raise self._refuse(rec, "a summary without any step")
            if last.get("status") == FLYING:
                where = f"t={last.get('t')}, line {last['_line']}"
                raise self._refuse(rec, f"a summary while the mission is still flying ({where})")
            self.summary = rec
            return
        if last is not None and last.get("status", FLYING) != FLYING:
            where = f"{last['status']} at t={last.get('t')}, line {last['_line']}"
            raise self._refuse(rec, f"a step after the mission ended ({where})")
        check_step_number(rec, self.steps, self.path)
        self.last, self.steps = rec, self.steps + 1

    def _refuse(self, rec: dict, message: str) -> LogError:
        n = rec["_line"]
        return LogError(f"line {n}: {message}", file=str(self.path), line=n, hint=SHAPE)


def check_step_number(rec: dict, t: int, path: Path) -> None:
    """A log's steps come in order: the step record ``rec`` must be step ``t``."""
    if rec.get("t") != t:
        raise LogError(
            f"line {rec['_line']}: step t={rec.get('t')} where t={t} was expected", file=str(path), line=rec["_line"]
        )


def _complete_lines(path: Path) -> tuple[list[bytes], bool]:
    """The log's complete lines (without their newlines), and whether an incomplete one follows them;
    a line longer than MAX_LOG_LINE is refused without being read whole."""
    out: list[bytes] = []
    try:
        with open(path, "rb") as f:
            for raw, ended in lines(f, MAX_LOG_LINE):
                if not ended:
                    return out, True
                out.append(raw)
    except LineTooLong as e:
        n = len(out) + 1
        raise LogError(
            f"line {n}: {e}, more than any record the monitor writes", file=str(path), line=n, hint=APPEND_ONLY
        ) from None
    except OSError as e:
        raise LogError(f"cannot read the mission log: {e.strerror or e}", file=str(path)) from None
    return out, False


def drop_incomplete_tail(path: Path) -> bool:
    """Cut an incomplete last line (a write a kill cut short) off the log before records are
    appended to it; True if there was one. Never through a symbolic link."""
    fd = os.open(path, os.O_RDWR | os.O_NOFOLLOW | os.O_CLOEXEC)
    try:
        size = os.fstat(fd).st_size
        end = _after_last_newline(fd, size)
        if end == size:
            return False
        os.ftruncate(fd, end)
        os.fsync(fd)
    finally:
        os.close(fd)
    return True


_CHUNK = 1 << 16


def _after_last_newline(fd: int, size: int) -> int:
    """The offset just after the file's last newline (0: it has none), read backwards in chunks."""
    pos = size
    while pos > 0:
        start = max(0, pos - _CHUNK)
        at = os.pread(fd, pos - start, start).rfind(b"\n")
        if at >= 0:
            return start + at + 1
        pos = start
    return 0


def has_complete_line(path: Path) -> bool:
    """Does the file hold a complete line (a header a kill did not cut short)? Read in chunks."""
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            if b"\n" in chunk:
                return True
    return False


def has_steps(path: Path) -> bool:
    """Does the log hold a complete record after its header (a step: something worth keeping of a
    run that failed)? A missing file holds none. Read in chunks."""
    seen = 0
    try:
        with open(path, "rb") as f:
            while chunk := f.read(_CHUNK):
                seen += chunk.count(b"\n")
                if seen >= 2:
                    return True
    except OSError:
        return False
    return False


def first_record(path: Path) -> dict | None:
    """The first line of the file as a JSON object (a log's header), or None: not there, not JSON,
    not an object, or longer than any record (not read whole)."""
    try:
        with open(path, "rb") as f:
            raw, _ = next(lines(f, MAX_LOG_LINE), (b"null", True))
        first = loads(raw.decode("utf-8"))
    except (OSError, ValueError, RecursionError):  # (LineTooLong and UnicodeDecodeError are ValueErrors)
        return None
    return first if isinstance(first, dict) else None


def is_mission_log(path: Path) -> bool:
    """Does the file start with a mission-log header?"""
    first = first_record(path)
    return first is not None and first.get("schema") in (schemas.MISSION_LOG, schemas.MISSION_LOG_1)


def strip_internal(rec: dict) -> dict:
    """A record without the reader's bookkeeping (``_line``)."""
    return {k: v for k, v in rec.items() if k != "_line"}


def strip_volatile(obj):
    """A record without its wall-clock fields and the hash chain that covers them (for comparing runs)."""
    if isinstance(obj, dict):
        return {k: strip_volatile(v) for k, v in obj.items() if k not in VOLATILE + CHAIN and k != "_line"}
    if isinstance(obj, list):
        return [strip_volatile(v) for v in obj]
    return obj
