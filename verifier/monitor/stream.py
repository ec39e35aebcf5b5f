"""Observation streams: one observed transition per JSON line, validated line by line."""

from __future__ import annotations

import os
import stat
import sys
from collections.abc import Iterator

import numpy as np

from twinguard.verifier.core import contract
from twinguard.verifier.core.errors import StreamError, show_names
from twinguard.verifier.core.jsonread import LineTooLong, lines, loads, not_json
from twinguard.verifier.core.options import MAX_OBSERVATION_LINE


class Stream:
    """One observed transition per line: {"action": A, "next": {variable: value, ...}} with an
    optional "state" (must be the mission's current state) and "t"."""

    KEYS = {"t", "state", "action", "next"}
    WHAT = "the observations"  # what its lines are, for the message when the file cannot be read
    ITEM = "an observation"  # what one line is, for the message on a line too long

    def __init__(self, source: str) -> None:
        self.name = "<stdin>" if source == "-" else source
        try:
            self._f = sys.stdin.buffer if source == "-" else open(source, "rb")
        except OSError as e:
            raise StreamError(f"cannot read {self.WHAT}: {e.strerror or e}", file=source) from None
        self.line = 0

    def __iter__(self) -> Iterator[tuple[int, dict]]:
        for raw in self._lines():
            self.line += 1
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as e:
                raise self.error(f"not UTF-8 text (byte {e.start + 1})") from None
            if not text.strip():
                continue
            try:
                obj = loads(text)
            except RecursionError:
                raise self.error("the JSON is nested too deeply") from None
            except ValueError as e:
                raise self.error(not_json(e)) from None
            self._check(obj)
            yield self.line, obj

    def _lines(self) -> Iterator[bytes]:
        """The stream's lines, none read beyond MAX_OBSERVATION_LINE bytes."""
        try:
            for raw, _ in lines(self._f, MAX_OBSERVATION_LINE):
                yield raw
        except LineTooLong as e:
            self.line += 1
            raise self.error(
                f"{e} ({self.ITEM} is one JSON object on one line, about 100 bytes)",
                hint="end every observation with a newline",
            ) from None

    def _check(self, obj) -> None:
        if not isinstance(obj, dict):
            raise self.error("an observation is a JSON object {\"action\": ..., \"next\": {...}}")
        unknown = sorted(set(obj) - self.KEYS)
        if unknown:
            raise self.error(f"unknown key(s) {show_names(unknown)}", hint="keys: action, next, state, t")
        for k in ("action", "next"):
            if k not in obj:
                raise self.error(f"missing \"{k}\"")
        if not isinstance(obj["action"], str):
            raise self.error("\"action\" must be a string")
        for k in ("next", "state"):
            if k in obj and (
                not isinstance(obj[k], dict)
                or any(isinstance(v, bool) or not isinstance(v, int) for v in obj[k].values())
            ):
                raise self.error(f"\"{k}\" must map variable names to integers")

    def error(self, message: str, hint: str | None = None) -> StreamError:
        return StreamError(message, file=self.name, line=self.line, hint=hint)

    def close(self) -> None:
        if self._f is not sys.stdin.buffer:
            self._f.close()


def check_source(source: str | None, what: str = Stream.WHAT) -> None:
    """Refuse, before any work, a stream that cannot be read: missing, a folder, not readable. (A
    named pipe is not opened here, which would wait for its writer: it is only checked to be
    readable.) None (a simulation) and "-" (stdin) need no check."""
    if source is None or source == "-":
        return
    try:
        if stat.S_ISFIFO(os.stat(source).st_mode):
            if not os.access(source, os.R_OK):
                raise PermissionError(13, os.strerror(13))
            return
        with open(source, "rb"):
            pass
    except OSError as e:
        raise StreamError(f"cannot read {what}: {e.strerror or e}", file=source) from None


def next_line(feed, stream: Stream):
    """(line number, observation), or (None, None) at the end of the stream."""
    try:
        return next(feed)
    except StopIteration:
        return None, None


def match_state(mm, values: dict, candidates: set[int] | None, stream: Stream, what: str) -> int:
    """The state among ``candidates`` whose variables have ``values`` (-1 if none); every variable
    but the sub-step counter must be given."""
    unknown = sorted(set(values) - set(mm.variables))
    if unknown:
        raise stream.error(
            f"\"{what}\": {show_names(unknown)} is not a variable of the model",
            hint=f"variables: {', '.join(mm.variables)}",
        )
    missing = [v for v in mm.variables if v != contract.PENDING and v not in values]
    if missing:
        raise stream.error(f"\"{what}\" lacks {', '.join(missing)}")
    idx = [mm.variables.index(v) for v in values]
    want = np.array([values[v] for v in values])
    pool = sorted(candidates) if candidates is not None else range(len(mm.table))
    hits = [s for s in pool if np.array_equal(mm.table[s, idx], want)]
    return hits[0] if hits else -1
