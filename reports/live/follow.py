"""Following a mission log while it is written: each :meth:`LogFollower.poll` returns the records
completed since the last one, checked as the log's reader checks them
(:mod:`twinguard.verifier.core.missionlog`: one JSON object a line, the header first, the hash
chain, the order of the records: missionlog.LogShape).

A line counts once its newline is there: the monitor writes and fsyncs every record with its
newline, so a line without one is still being written (or was cut short by a kill, and a resume
drops it) and is left for a later poll. A log that shrinks or is replaced by another file was
rewritten (a mission started afresh in the same place): the follower says so (:attr:`reset`) and
reads no further. A line that breaks the rules stops the follower with :attr:`problem` -- the
records before it were shown; nothing after it is.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from twinguard.verifier.core.errors import LogError
from twinguard.verifier.core.missionlog import (
    GENESIS,
    LogShape,
    check_link,
    check_schema,
    parse_record,
    strip_internal,
)
from twinguard.verifier.core.options import MAX_LOG_LINE

MAX_LINE = MAX_LOG_LINE  # bytes: a longer line without its newline is not a record being written


@dataclass(frozen=True)
class Record:
    """One complete line of the log: its number, its kind and the record as one line of strict JSON."""

    line: int
    kind: str
    text: str


class LogFollower:
    """The records of the mission log at ``path``, as they are appended."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.problem: str | None = None  # why following stopped at a bad line
        self.reset = False  # the log was rewritten under the follower
        self.finished = False  # the summary was read: nothing more will come
        self._offset = 0  # bytes of complete lines read
        self._line = 0
        self._prev = GENESIS
        self._chained: bool | None = None  # None: the header is still to come
        self._shape = LogShape(self.path)  # the order of the records after the header, as read_log checks it
        self._identity: tuple[int, int] | None = None

    @property
    def stopped(self) -> bool:
        return self.finished or self.reset or self.problem is not None

    def poll(self) -> list[Record]:
        """The records completed since the last call (none while the log does not exist yet)."""
        if self.stopped:
            return []
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            return []
        except OSError as e:
            self.problem = f"{self.path}: cannot read the mission log ({e.strerror or e})"
            return []
        identity = (st.st_dev, st.st_ino)
        if (self._identity is not None and identity != self._identity) or st.st_size < self._offset:
            self.reset = True
            return []
        self._identity = identity
        if st.st_size == self._offset:
            return []
        try:
            with open(self.path, "rb") as f:
                f.seek(self._offset)
                data = f.read(min(st.st_size - self._offset, MAX_LINE + 1))  # a long log: in pieces
        except OSError as e:
            self.problem = f"{self.path}: cannot read the mission log ({e.strerror or e})"
            return []
        end = data.rfind(b"\n")
        if end < 0:
            if len(data) > MAX_LINE:
                self.problem = f"{self.path}:{self._line + 1}: a line longer than {MAX_LINE} bytes"
            return []
        out = []
        for raw in data[:end].split(b"\n"):
            self._offset += len(raw) + 1
            try:
                out.append(self._record(raw))
            except LogError as e:
                self.problem = str(e)
                break
            if self.finished:
                break
        return out

    def _record(self, raw: bytes) -> Record:
        self._line += 1
        rec = parse_record(raw, self._line, self.path)
        first = self._chained is None
        if first:
            self._chained = check_schema(rec, self.path)
        if self._chained:
            self._prev = check_link(rec, self._prev, self.path)
        if not first:
            self._shape.add(rec)
        if rec["kind"] == "summary":
            self.finished = True
        try:  # one line of strict JSON, whatever whitespace the log holds (JSON allows a CR between tokens)
            text = json.dumps(strip_internal(rec), ensure_ascii=False, separators=(",", ":"), allow_nan=False)
        except ValueError:
            raise LogError(
                f"line {self._line} holds NaN or infinity as a number", file=str(self.path), line=self._line
            ) from None
        return Record(self._line, str(rec["kind"]), text)
