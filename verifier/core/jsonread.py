"""Reading JSON: the one parser of every JSON text twinguard reads (observation lines, mission logs,
report.json, scheduler files, policy maps, campaign and sweep documents, run-folder markers).

* :func:`loads` -- ``json.loads``, except that an object naming one key twice is refused with a
  :class:`DuplicateKeyError`. RFC 8259 leaves the meaning of such an object open and Python keeps
  the last value silently, so ``{"action": "gentle_north", "action": "aggressive_north"}`` would
  credit the wrong manoeuvre, and a forged ``"outcome"`` could hide behind a valid hash. The error
  is a ``json.JSONDecodeError`` (a ``ValueError``): every reader's handling of bad JSON applies.
* :func:`not_json` -- what is wrong with a text that did not parse, as a message says it after the
  place (``obs.jsonl:3: ...``): ``not JSON (Expecting value, column 1)``, or ``ambiguous JSON (the
  key "action" appears twice in one object, columns 2 and 40)``.
* :func:`lines` -- the lines of a JSON-lines file or stream, each at most ``limit`` bytes: a longer
  one raises :class:`LineTooLong` once ``limit + 1`` bytes of it are read, so a line without end
  (``/dev/zero``, a file without newlines) costs that much memory and no more.

Pure standard library; imports only :mod:`twinguard.verifier.core`.
"""

from __future__ import annotations

import json
import json.decoder
from collections.abc import Iterator
from typing import IO, Any

from .errors import json_problem, show_name

__all__ = ["DuplicateKeyError", "LineTooLong", "lines", "loads", "not_json"]

scanstring = json.decoder.scanstring  # type: ignore[attr-defined]  # (public in json.decoder, untyped)


class DuplicateKeyError(json.JSONDecodeError):
    """An object names ``key`` twice: first at character ``first``, again at ``pos``."""

    def __init__(self, key: str, doc: str, first: int, pos: int):
        super().__init__(f"the key \"{show_name(key)}\" appears twice in one object", doc, pos)
        self.key = key
        self.first = first

    def __reduce__(self):
        return (type(self), (self.key, self.doc, self.first, self.pos))

    def where(self) -> str:
        """Both places: ``columns 2 and 40`` on one line, else ``lines 3 and 9``."""
        first_line = self.doc.count("\n", 0, self.first) + 1
        if first_line == self.lineno:
            first_col = self.first - (self.doc.rfind("\n", 0, self.first) + 1) + 1
            return f"columns {first_col} and {self.colno}"
        return f"lines {first_line} and {self.lineno}"


class _Repeated(Exception):
    """Raised by the object hook; :func:`loads` turns it into a DuplicateKeyError with its places."""


def _unique(pairs: list[tuple[str, Any]]) -> dict:
    obj = dict(pairs)
    if len(obj) != len(pairs):
        raise _Repeated
    return obj


def loads(text: str) -> Any:
    """``json.loads(text)``, refusing an object with a repeated key (:class:`DuplicateKeyError`)."""
    try:
        return json.loads(text, object_pairs_hook=_unique)
    except _Repeated:
        key, first, pos = _first_repeat(text)
        raise DuplicateKeyError(key, text, first, pos) from None


def _first_repeat(text: str) -> tuple[str, int, int]:
    """The first repeated key of the (valid) JSON ``text`` in reading order: (key, where it first
    appears, where it appears again). Only run once a repeat is known to be there."""
    stack: list[dict[str, int] | None] = []  # per open object its keys (and where); None: an array
    expect_key = False
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c == '"':
            s, end = scanstring(text, i + 1)
            if expect_key and stack and stack[-1] is not None:
                if s in stack[-1]:
                    return s, stack[-1][s], i
                stack[-1][s] = i
                expect_key = False
            i = end
            continue
        if c == "{":
            stack.append({})
            expect_key = True
        elif c == "[":
            stack.append(None)
        elif c in "}]":
            stack.pop()
        elif c == ",":
            expect_key = bool(stack) and stack[-1] is not None
        i += 1
    return "", 0, 0  # (unreachable for a text the hook refused)


def not_json(e: ValueError) -> str:
    """What is wrong with a JSON text, from its parse error: ``not JSON (...)`` with json's message
    and column, or ``ambiguous JSON (...)`` naming a repeated key and both its places."""
    if isinstance(e, DuplicateKeyError):
        return f"ambiguous JSON ({e.msg}, {e.where()})"
    return f"not JSON ({json_problem(e)})"


class LineTooLong(ValueError):
    """A line longer than the reader's limit (in bytes)."""

    def __init__(self, limit: int):
        super().__init__(f"the line is longer than {limit:,} bytes")
        self.limit = limit


def lines(f: IO[bytes], limit: int) -> Iterator[tuple[bytes, bool]]:
    """Each line of the binary file or stream ``f``, without its newline, and whether it ended with
    one (False only for a last line that stops at the end of the input). Reads at most ``limit + 1``
    bytes at a time; a line longer than ``limit`` bytes raises :class:`LineTooLong` (the caller
    knows which line it was reading)."""
    while True:
        raw = f.readline(limit + 1)
        if not raw:
            return
        if raw.endswith(b"\n"):
            yield raw[:-1], True
        elif len(raw) > limit:
            raise LineTooLong(limit)
        else:
            yield raw, False
