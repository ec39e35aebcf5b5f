"""Default values of a PRISM file's undefined constants, written where PRISM and Storm ignore them.

PRISM's ``-const`` and Storm's ``--constants`` set only a constant the file leaves undefined (both
refuse to redefine one: "Constant ... has already been defined in the model", "Illegally defining
already defined constant"), so a constant that should be swept from the command line must be
declared without a value. twinguard gives such a constant a default in a comment on its own
declaration line::

    const double failure_cost; // twinguard-default: 2000

PRISM and Storm see an undefined constant and need it on their command line; every twinguard
command that reads the file takes the default unless ``--const`` sets the constant. The generated
models declare their costs this way, so that ``prism -const failure_cost=0:500:2000`` sweeps them
as they are and twinguard's numbers stay the scenario's. Pure standard library."""

from __future__ import annotations

import re
from pathlib import Path

from .errors import ModelError

MARK = "twinguard-default:"
_NUMBER = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
_DECLARATION = re.compile(
    r"^\s*const\s+(?P<type>double|int)\s+(?P<name>[A-Za-z_][A-Za-z0-9_]*)\s*;\s*//\s*"
    + re.escape(MARK)
    + r"\s*(?P<value>\S+)(?:\s.*)?$"
)
_INTEGER = re.compile(r"^[-+]?\d+$")
_FORM = f"const double NAME; // {MARK} VALUE"


def declaration(name: str, value: str, kind: str = "double") -> str:
    """The declaration line of an undefined constant with its default (the form :func:`defaults` reads)."""
    return f"const {kind} {name}; // {MARK} {value}"


def defaults(text: str, file: str | None = None) -> dict[str, str]:
    """Constant name -> its default's text, from every line of ``text`` that carries the mark.
    A marked line of another form, a value that is no number (or no integer for an ``int``), and
    a second default of one constant are errors naming the file and line."""
    found: dict[str, tuple[str, int]] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        if MARK not in line:
            continue
        m = _DECLARATION.match(line)
        if m is None:
            raise ModelError(
                f"a '{MARK}' comment belongs on the declaration of an undefined constant, alone",
                file=file,
                line=number,
                hint=f"write it as: {_FORM}",
            )
        name, value = m.group("name"), m.group("value")
        if not re.fullmatch(_NUMBER, value) or (m.group("type") == "int" and not _INTEGER.match(value)):
            what = "an integer" if m.group("type") == "int" else "a number"
            raise ModelError(f"the default of {name}, {value!r}, is not {what}", file=file, line=number)
        if name in found:
            raise ModelError(
                f"constant {name} has a second default (the first is on line {found[name][1]})",
                file=file,
                line=number,
            )
        found[name] = (value, number)
    return {name: value for name, (value, _) in found.items()}


def file_defaults(path: str | Path) -> dict[str, str]:
    """:func:`defaults` of a file; none for a path that is no readable file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return {}
    return defaults(text, str(p))
