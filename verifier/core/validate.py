"""The JSON Schemas (draft 2020-12) of the documents twinguard writes, and the one check of a
document against them.

The schemas ship with the package in ``verifier/core/jsonschema/``: one file per schema id of
:mod:`.schemas`, named after it (``twinguard.safety-report/1`` ->
``twinguard.safety-report-1.schema.json``), with that id as its ``$id``. Each file stands alone, so
any draft 2020-12 validator can use it. Every document carries its id in its ``schema`` field; a
mission log (JSON lines) carries it in its header, and every line of the log is one record of it.

Objects are open: a field the schema does not name is allowed (a reader ignores what it does not
know); a field it names must have the documented type and range.

    validate(doc)                  # the schema named by doc["schema"]; returns the id
    validate(doc, schemas.INSPECT) # a document without (or before) its id
    validate_file("run/report.json"), validate_file("run/mission.jsonl")

A document that does not follow its schema raises :class:`~.errors.TwinguardError` (exit code 2)
naming the file, the line (JSON lines) and the JSON path of the problem, e.g.
``run/report.json: field '$.results.max_safety.lower': 1.5 is greater than the maximum of 1``.
"""

from __future__ import annotations

from functools import cache
from importlib import resources
from pathlib import Path

from .errors import TwinguardError
from .jsonread import LineTooLong, lines, loads, not_json
from .options import MAX_LOG_LINE

FOLDER = "jsonschema"  # inside verifier/core
SUFFIX = ".schema.json"
DRAFT = "https://json-schema.org/draft/2020-12/schema"

__all__ = ["file_name", "shipped", "schema_for", "validate", "validate_file", "DRAFT"]


def file_name(schema_id: str) -> str:
    """The file of a schema id: ``twinguard.safety-report/1`` -> ``twinguard.safety-report-1.schema.json``."""
    return schema_id.replace("/", "-") + SUFFIX


def _folder():
    return resources.files("twinguard.verifier.core").joinpath(FOLDER)


@cache
def shipped() -> tuple[str, ...]:
    """The ids of the schemas shipped with the package, sorted."""
    ids = []
    for entry in _folder().iterdir():
        if entry.name.endswith(SUFFIX):
            ids.append(loads(entry.read_text(encoding="utf-8"))["$id"])
    return tuple(sorted(ids))


@cache
def schema_for(schema_id: str) -> dict:
    """The JSON Schema of ``schema_id`` (a dict; do not modify it)."""
    if not isinstance(schema_id, str) or schema_id not in shipped():
        raise TwinguardError(
            f"no JSON Schema for the id {schema_id!r}", hint=f"twinguard writes {', '.join(shipped())}"
        )
    return loads(_folder().joinpath(file_name(schema_id)).read_text(encoding="utf-8"))


@cache
def _validator(schema_id: str):
    from jsonschema import Draft202012Validator

    return Draft202012Validator(schema_for(schema_id))


def _position(doc, path) -> list[int]:
    """Where ``path`` lies in ``doc``, in the document's own order (array index, key position)."""
    out, node = [], doc
    for step in path:
        if isinstance(node, dict):
            keys = list(node)
            out.append(keys.index(step) if step in node else len(keys))
        else:
            out.append(step if isinstance(step, int) else 0)
        try:
            node = node[step]
        except (KeyError, IndexError, TypeError):
            node = None
    return out


def _first_problem(doc, errors):
    """The problem to report: the first in the document's order (a missing field at its object's
    place), then, inside anyOf/oneOf, jsonschema's most specific branch error."""
    from jsonschema.exceptions import best_match

    errors = list(errors)
    if not errors:
        return None
    first = min(errors, key=lambda e: (_position(doc, e.absolute_path), e.validator in ("anyOf", "oneOf")))
    return best_match([first])


def validate(doc, schema_id: str | None = None, *, file: str | None = None, line: int | None = None) -> str:
    """Check ``doc`` against the schema ``schema_id`` (default: the one its ``schema`` field names);
    return the id it was checked against. ``file``/``line``: where the document came from, for the
    error message."""
    if schema_id is None:
        schema_id = doc.get("schema") if isinstance(doc, dict) else None
        if schema_id is None:
            raise TwinguardError(
                "the document has no \"schema\" field naming its JSON Schema",
                file=file,
                line=line,
                hint=f"give the schema id explicitly (one of {', '.join(shipped())})",
            )
    problem = _first_problem(doc, _validator(schema_id).iter_errors(doc))
    if problem is not None:
        raise TwinguardError(
            f"does not follow {schema_id}: {problem.message}", file=file, line=line, field=problem.json_path
        )
    return schema_id


def _load(path: Path, text: str, line: int | None = None):
    try:
        return loads(text)
    except RecursionError:
        raise TwinguardError("JSON nested too deeply", file=str(path), line=line) from None
    except ValueError as e:
        raise TwinguardError(not_json(e), file=str(path), line=line or getattr(e, "lineno", None)) from None


def validate_file(path, schema_id: str | None = None) -> str:
    """Check a file twinguard wrote: a JSON document, or JSON lines (``.jsonl``: a mission log, whose
    header names the schema of every record; read line by line, none beyond MAX_LOG_LINE bytes).
    Returns the schema id."""
    path = Path(path)
    if path.suffix == ".jsonl":
        return _validate_lines(path, schema_id)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise TwinguardError(f"not UTF-8 text (byte {e.start + 1})", file=str(path)) from None
    except OSError as e:
        raise TwinguardError(f"cannot read the file: {e.strerror or e}", file=str(path)) from None
    return validate(_load(path, text), schema_id, file=str(path))


def _validate_lines(path: Path, schema_id: str | None) -> str:
    n = 0
    try:
        with open(path, "rb") as f:
            for n, (raw, _) in enumerate(lines(f, MAX_LOG_LINE), start=1):
                try:
                    text = raw.decode("utf-8")
                except UnicodeDecodeError as e:
                    raise TwinguardError(f"not UTF-8 text (byte {e.start + 1})", file=str(path), line=n) from None
                record = _load(path, text, n)
                schema_id = validate(record, schema_id, file=str(path), line=n)  # line 1: the header's id
    except LineTooLong as e:
        raise TwinguardError(str(e), file=str(path), line=n + 1) from None
    except OSError as e:
        raise TwinguardError(f"cannot read the file: {e.strerror or e}", file=str(path)) from None
    if n == 0:
        raise TwinguardError("the file holds no record", file=str(path))
    assert schema_id is not None  # the first record's id, or the one given
    return schema_id
