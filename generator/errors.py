"""The one exception family of twinguard.

Every error a user can cause is a :class:`TwinguardError`; its message says what is wrong, where
(file, line, field) and how to fix it. The CLI prints ``error: <message>`` and exits with
:attr:`TwinguardError.exit_code` (2 for bad input), never with a traceback.
"""

from __future__ import annotations


class TwinguardError(Exception):
    """Base class: a problem the user can fix; the message names the fix."""

    exit_code = 2

    def __init__(self, message: str, *, file: str | None = None, line: int | None = None,
                 column: int | None = None, field: str | None = None, hint: str | None = None):
        self.message = message
        self.file = file
        self.line = line
        self.column = column
        self.field = field
        self.hint = hint
        super().__init__(self.format())

    def location(self) -> str:
        parts = [p for p in (self.file, self.line, self.column) if p is not None]
        return ":".join(str(p) for p in parts)

    def format(self) -> str:
        where = self.location()
        text = f"{where}: " if where else ""
        if self.field:
            text += f"field '{self.field}': "
        text += self.message
        if self.hint:
            text += f" ({self.hint})"
        return text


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
