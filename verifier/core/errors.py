"""The one exception family of twinguard, for every package (generator, Storm layer, planning,
monitor, twin, reports, CLI).

Every error a user can cause is a :class:`TwinguardError`; its message says what is wrong, where
(file, line, field) and how to fix it. The CLI prints ``error: <message>`` and exits with
:attr:`TwinguardError.exit_code`, never with a traceback:

* 2 -- bad input (scenario, PRISM file, property, option, stream, log): every class but the two below;
* 4 -- :class:`StormFailure` (Storm failed on valid-looking input) and :class:`CertificateError`
  (an independent re-check disagrees with what Storm reported).
"""

from __future__ import annotations

from collections.abc import Iterable

MAX_MESSAGE = 1000  # characters: a message echoes input, and input can be megabytes long


def show_name(name: object) -> str:
    """A name from the input (a TOML key or section, a file, a JSON key, a variable given on the command
    line) as a message echoes it: on one line, like ``repr`` without the quotes -- a control or other
    unprintable character (a newline, a tab, U+2028, ...) as its escape, a backslash doubled."""
    return "".join(c if c.isprintable() and c != "\\" else repr(c)[1:-1] for c in str(name))


def show_names(names: Iterable[object]) -> str:
    """Several names, each as :func:`show_name` shows it, joined with ", "."""
    return ", ".join(show_name(n) for n in names)


def json_problem(e: ValueError) -> str:
    """What is wrong with a JSON text, from json.loads' error: a JSONDecodeError's message and
    column, or a plain ValueError's (an integer of more digits than Python converts)."""
    msg = getattr(e, "msg", None)
    if msg is None:
        return str(e).split(";")[0]
    column = getattr(e, "colno", None)
    return f"{msg}, column {column}" if column else msg


def _cut(text: str, limit: int) -> str:
    """``text`` cut to ``limit`` characters, saying how much was left out."""
    text = str(text)
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... ({len(text) - limit} more characters)"


class TwinguardError(Exception):
    """Base class: a problem the user can fix; the message names the fix."""

    exit_code = 2

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        line: int | None = None,
        column: int | None = None,
        field: str | None = None,
        hint: str | None = None,
    ) -> None:
        self.message = message
        self.file = file
        self.line = line
        self.column = column
        self.field = field
        self.hint = hint
        super().__init__(self.format())

    def __reduce__(self) -> tuple[object, ...]:
        # keep the class and every field across processes (errors come back from isolated children)
        return (_rebuild, (type(self), self.message, self.file, self.line, self.column, self.field, self.hint))

    def location(self) -> str:
        parts = [p for p in (self.file, self.line, self.column) if p is not None]
        return ":".join(show_name(p) for p in parts)

    def format(self) -> str:
        where = self.location()
        text = f"{where}: " if where else ""
        if self.field:  # a field name as written, on one line (a TOML key may hold a newline)
            text += f"field '{_cut(show_name(self.field), 200)}': "
        text += _cut(self.message, MAX_MESSAGE)
        if self.hint:
            text += f" ({_cut(self.hint, 400)})"
        return text


def _rebuild(cls, message, file, line, column, field, hint):
    return cls(message, file=file, line=line, column=column, field=field, hint=hint)


class ScenarioError(TwinguardError):
    """A scenario file is missing, malformed or has an invalid value."""


class TemplateError(TwinguardError):
    """A model template is missing or failed to render."""


class ModelError(TwinguardError):
    """A PRISM model or property does not parse or does not build."""


class UsageError(TwinguardError):
    """Command-line options that do not fit together."""


class StormFailure(TwinguardError):
    """Storm itself failed on valid-looking input (wrapped RuntimeError, with Storm's log)."""

    exit_code = 4


class CertificateError(TwinguardError):
    """An independent re-check disagrees with what the model checker reported."""

    exit_code = 4


class InUseError(UsageError):
    """A run folder another process is writing into (twinguard.verifier.core.locks): refused, naming it."""


class LogError(TwinguardError):
    """A mission log that cannot be resumed or shown (corrupt, from another scenario, other options)."""


class StreamError(TwinguardError):
    """A malformed line in an observation stream."""


class LimitError(UsageError):
    """The input needs more states, time or memory than its limit allows (exit 2)."""
