"""PRISM programs: parse a file, define constants, parse properties, describe a program (what
``twinguard inspect`` shows)."""

from __future__ import annotations

import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any, overload

import stormpy

from twinguard.verifier.core.defaults import file_defaults
from twinguard.verifier.core.errors import ModelError, UsageError, show_name, show_names

from ._calls import STORM_ERRORS, locate_identifier, stage, storm_log, storm_message
from ._handles import Program, Property


def parse_program(path: str | Path) -> Program:
    """Parse a PRISM MDP file; syntax errors come out as ``file:line:col: message``."""
    path = str(path)
    if not Path(path).is_file():
        raise ModelError("no such PRISM file", file=path)
    try:
        Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ModelError(f"cannot read the PRISM file: {e}", file=path) from None
    stage(f"parsing {path}")
    with storm_log() as log:
        try:
            prog = stormpy.parse_prism_program(path)
            err = None
        except STORM_ERRORS as e:
            err = e
    if err is not None:
        msg = storm_message(err, log["text"])
        m = re.search(r"Parsing error at (\d+):(\d+):\s*(.*)", msg, re.S)
        if m:
            raise ModelError(
                f"syntax error: {_with_caret(m.group(3))}", file=path, line=int(m.group(1)), column=int(m.group(2))
            )
        m = re.search(r"line (\d+)", msg)
        line, col = (int(m.group(1)), None) if m else locate_identifier(path, msg)
        if line is None:
            line = _locate_probability(path, msg)
        raise ModelError(msg, file=path, line=line, column=col)
    kind = str(prog.model_type).split(".")[-1]
    if kind != "MDP":
        raise ModelError(
            f"twinguard verifies MDPs; this program is a {kind}", file=path, hint="declare the model type 'mdp'"
        )
    return prog


def _locate_probability(path: str, message: str) -> int | None:
    """Best effort: the line of the command whose probability an error quotes ("negative
    probabilities in '-(1/2)'"): found in the program parsed without simplification, then by its
    action label among the file's lines."""
    m = re.search(r"probabilit\w* in '([^']+)'", message)
    if not m:
        return None
    with storm_log():
        try:
            prog = stormpy.parse_prism_program(path, simplify=False)
        except STORM_ERRORS:
            return None
    for module in prog.modules:
        seen: dict[str, int] = {}
        for c in module.commands:
            nth = seen.get(c.action_name, 0)
            seen[c.action_name] = nth + 1
            if any(str(u.probability_expression) == m.group(1) for u in c.updates):
                label = re.compile(r"\[\s*" + re.escape(c.action_name) + r"\s*\]")
                text = Path(path).read_text(encoding="utf-8").splitlines()
                hits = [i for i, line in enumerate(text, 1) if label.search(line.split("//")[0])]
                return hits[nth] if nth < len(hits) else None
    return None


def _with_caret(detail: str) -> str:
    """Storm's "expecting X, here:" with the quoted source line and its caret each on a line of
    their own (the caret under the column), as compilers print them."""
    head, sep, rest = detail.partition("here:")
    quoted = [line.replace("\t", "  ", 1).rstrip() for line in rest.splitlines() if line.strip()]
    if sep and len(quoted) >= 2 and quoted[-1].strip() == "^":
        return " ".join(head.split()).rstrip(",") + "\n" + "\n".join(quoted[-2:])
    return " ".join(detail.split())


def _property_parse_error(message: str, text: str) -> tuple[int, int, str] | None:
    """Storm's "Parsing error at L:C: expecting X, here:" with its quoted line and caret, as (line,
    column, "expecting X") in ``text``, on one line. Storm counts from the start of the part it was
    parsing (``F x=1]`` of ``Pmax=? [F x=1]``), and quotes the rest of that line: the column is moved
    to where that quoted rest stands in ``text``; if it stands nowhere, the detail quotes it."""
    m = re.search(r"Parsing error at (\d+):(\d+):\s*(.*)", message, re.S)
    if not m:
        return None
    line, column = int(m.group(1)), int(m.group(2))
    head, sep, rest = m.group(3).partition("here:")
    detail = " ".join(head.split()).rstrip(",")
    quoted = [q[1:] if q.startswith("\t") else q for q in rest.split("\n")]
    quoted = [q.rstrip() for q in quoted if q.strip()]
    if not (sep and len(quoted) >= 2 and quoted[-1].strip() == "^"):
        return line, column, " ".join(m.group(3).split())
    snippet = quoted[-2]
    lines = [t.rstrip() for t in text.splitlines()] or [""]
    order = ([line - 1] if 0 < line <= len(lines) else []) + list(range(len(lines)))
    for i in order:
        if lines[i].endswith(snippet):
            return i + 1, len(lines[i]) - len(snippet) + column, detail
    return line, column, f"{detail} (column {column} of '{show_name(snippet)}')"


@overload
def define_constants(prog: Program, constants: dict[str, str], file: str, properties: None = None) -> Program: ...
@overload
def define_constants(
    prog: Program, constants: dict[str, str], file: str, properties: list[Property]
) -> tuple[Program, list[Property]]: ...
def define_constants(
    prog: Program, constants: dict[str, str], file: str, properties: list[Property] | None = None
) -> Program | tuple[Program, list[Property]]:
    """Substitute the given constants (in the program, and in ``properties`` if given: then the
    result is (program, properties)); unknown names are an error. A constant the program leaves
    undefined and ``constants`` does not set takes its default from ``file``, if the file gives it
    one (:mod:`twinguard.verifier.core.defaults`: ``const double c; // twinguard-default: 3``)."""
    constants = constants or {}
    known = {c.name for c in prog.constants}
    unknown = sorted(set(constants) - known)
    if unknown:
        raise UsageError(
            f"--const names unknown constant(s) {show_names(unknown)}",
            hint=f"the model's constants: {', '.join(sorted(known)) or 'none'}",
        )
    constants = {**defaults_of(prog, file, constants), **constants}
    if not constants:
        return prog if properties is None else (prog, list(properties))
    spec = ",".join(f"{k}={v}" for k, v in constants.items())
    with storm_log() as log:
        try:
            if properties is None:
                prog, _ = stormpy.instantiate_constants(prog, spec)
            else:
                prog, properties = stormpy.instantiate_constants(prog, spec, list(properties))
            err = None
        except STORM_ERRORS as e:
            err = e
    if err is not None:
        msg = storm_message(err, log["text"])
        if "probabilit" in msg:
            raise ModelError(
                f"at {spec} the probabilities of a command are not a distribution: {msg}",
                file=file,
                line=_locate_probability(file, msg),
            )
        raise UsageError(f"cannot set constants {spec}: {msg}", hint=file)
    return prog if properties is None else (prog, list(properties))


def defaults_of(prog: Program, file: str, given: dict[str, str] | None = None) -> dict[str, str]:
    """The defaults ``file`` gives the constants ``prog`` leaves undefined and ``given`` does not set
    (the file is read only when some constant is open)."""
    open_names = {c.name for c in prog.get_undefined_constants()} - set(given or {})
    if not open_names:
        return {}
    return {k: v for k, v in file_defaults(file).items() if k in open_names}


def check_assigned_ranges(prog: Program, path: str) -> None:
    """No command may assign an integer variable whose range has one value (``t : [0..0]``, as
    ``--const`` may make it): Storm (stormpy 2.0) builds such a program wrongly -- the assignment
    clears the bits of the next variable, a state the program cannot reach -- and the answers with it.
    The error names the variable's declaration; such a variable is a constant."""
    assigned = {a.variable.name for m in prog.modules for c in m.commands for u in c.updates for a in u.assignments}
    variables = list(prog.global_integer_variables) + [v for m in prog.modules for v in m.integer_variables]
    for v in variables:
        if v.name not in assigned:
            continue
        try:
            lo, hi = v.lower_bound_expression.evaluate_as_int(), v.upper_bound_expression.evaluate_as_int()
        except STORM_ERRORS:  # a bound that is not a number yet (an undefined constant)
            continue
        if lo == hi:
            raise ModelError(
                f"variable {show_name(v.name)} has the one-value range [{lo}..{hi}] and a command "
                "assigns it, which Storm builds wrongly (it reaches states the program cannot)",
                file=path,
                line=_declaration_line(path, v.name),
                hint=f"make it a constant (const int {show_name(v.name)} = {lo};) or widen its range",
            )


def _declaration_line(path: str, name: str) -> int | None:
    """Best effort: the line of the file that declares variable ``name`` (``name : [...``)."""
    declaration = re.compile(r"^\s*(global\s+)?" + re.escape(name) + r"\s*:\s*\[")
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return None
    return next((i for i, line in enumerate(lines, 1) if declaration.match(line.split("//")[0])), None)


def parameter_names(prog: Program) -> list[str]:
    """The program's undefined ``double`` constants (its parameters), in declaration order."""
    return [c.name for c in prog.get_undefined_constants() if str(c.type) == "rational"]


def parse_property(text: str, prog: Program, *, what: str = "property") -> Property:
    """Exactly one property, parsed against the program (its labels, variables, reward names)."""
    with storm_log() as log:
        try:
            props = stormpy.parse_properties(text, prog)
            err = None
        except STORM_ERRORS as e:
            err, props = e, []
    if err is not None:
        msg = storm_message(err, log["text"])
        parsed = _property_parse_error(msg, text)
        if parsed is None:
            problem = " ".join(msg.split())
        else:
            line, column, detail = parsed
            at = f"column {column}" if line == 1 and "\n" not in text else f"line {line}, column {column}"
            problem = f"{detail} at {at}"
        raise UsageError(f"invalid {what} {text!r}: {problem}")
    if len(props) != 1:
        raise UsageError(f"{what} {text!r} must be exactly one property, got {len(props)}")
    _check_names(text, prog, what)
    return props[0]


PROPERTY_FILE_SUFFIXES = (".props", ".prop", ".pctl", ".csl", ".pltl")
MAX_PROPERTY_FILE_BYTES = 1_000_000


def is_property_file(entry: str) -> bool:
    """A ``--property`` argument names a file (Storm's ``--prop FILE``) if it is one, or if it has a
    properties file's suffix (then a missing file is an error, not a formula)."""
    return Path(entry).suffix in PROPERTY_FILE_SUFFIXES or ("[" not in entry and Path(entry).is_file())


def parse_property_file(path: str | Path, prog: Program) -> list[tuple[str, Property]]:
    """Every property of a properties file (constants, comments, ``"name":`` prefixes as PRISM and
    Storm write them), parsed once against the program. Each is keyed ``FILE:"name"`` (or
    ``FILE#k``, the k-th property, when unnamed)."""
    path = Path(path)
    if not path.is_file():
        raise UsageError("no such properties file", hint=f"--property {path}")
    if path.stat().st_size > MAX_PROPERTY_FILE_BYTES:
        raise UsageError(f"properties file {path} is larger than {MAX_PROPERTY_FILE_BYTES:,} bytes")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise UsageError(f"cannot read properties file {path}: {e}") from None
    with storm_log() as log:
        try:
            props = stormpy.parse_properties(text, prog)
            err = None
        except STORM_ERRORS as e:
            err, props = e, []
    if err is not None:
        msg = storm_message(err, log["text"])
        parsed = _property_parse_error(msg, text)
        if parsed is not None:
            line, column, detail = parsed
            raise UsageError(f"invalid property: {detail}", file=str(path), line=line, column=column)
        raise UsageError(f"invalid properties: {' '.join(msg.split())}", file=str(path))
    if not props:
        raise UsageError(
            "the file holds no property", file=str(path), hint="write one per line, e.g. Pmax=? [F \"goal\"];"
        )
    _check_names(text, prog, "property", file=str(path))
    out = []
    for k, prop in enumerate(props, start=1):
        name = prop.get_name()
        named = bool(name) and not name.isdigit()
        out.append((f'{path.name}:"{name}"' if named else f"{path.name}#{k}", prop))
    return out


def parse_properties(entries: tuple[str, ...], prog: Program) -> list[tuple[str, Property]]:
    """``--property`` arguments (formulas, or files of them) as (key, parsed property), in order:
    a formula is keyed by its text, a file's properties as :func:`parse_property_file` keys them."""
    out: list[tuple[str, Property]] = []
    for entry in entries:
        if is_property_file(entry):
            out += parse_property_file(entry, prog)
        else:
            out.append((entry, parse_property(entry, prog)))
    keys = [k for k, _ in out]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise UsageError(f"property {twice[0]} is given twice")
    return out


def _check_names(text: str, prog: Program, what: str, file: str | None = None) -> None:
    """Every quoted name of a property must be a label of the program (or Storm's "init" and
    "deadlock"), and every name in braces (R{"name"}, a reward bound F{"name"}<=5) one of its reward
    structures: Storm only finds out while checking, as its own failure. With ``file``, ``text`` is
    that file's and the error names the line."""
    for number, line in enumerate(text.splitlines() if file else [text], start=1):
        formula = re.sub(r"//.*", "", line) if file else line
        formula = re.sub(r'(^|;)\s*"[^"]*"\s*:', r"\1", formula)  # a property's own name ("name": ...)
        where: dict[str, Any] = {"file": file, "line": number} if file else {}
        subject = "a property" if file else f"{what} {text!r}"
        # a name in braces is a reward structure's: R{"name"}, or a reward bound F{"name"}<=5
        for m in re.finditer(r'(\{\s*)?"([^"]*)"', formula):
            name = m.group(2)
            if m.group(1):
                if not prog.has_reward_model(name):
                    known = ", ".join(r.name for r in prog.reward_models) or "none"
                    raise UsageError(
                        f"{subject} names the reward structure \"{show_name(name)}\", which the model lacks",
                        hint=f"reward structures: {known}",
                        **where,
                    )
            elif name not in ("init", "deadlock") and not prog.has_label(name):
                known = ", ".join(lab.name for lab in prog.labels) or "none"
                raise UsageError(
                    f"{subject} names the label \"{show_name(name)}\", which the model lacks",
                    hint=f"labels: {known}",
                    **where,
                )


def program_variables(prog: Program) -> list[str]:
    """The program's variable names: globals first, then each module's, integers before booleans."""
    names = [v.name for v in prog.global_integer_variables] + [v.name for v in prog.global_boolean_variables]
    for m in prog.modules:
        names += [v.name for v in m.integer_variables] + [v.name for v in m.boolean_variables]
    return names


def has_labels_and_reward(prog: Program, labels: Iterable[str], reward: str) -> bool:
    return all(prog.has_label(lab) for lab in labels) and prog.has_reward_model(reward)


def describe(
    path: str | Path, constants: dict[str, str] | None = None, *, with_size: bool = True, max_states: int | None = None
) -> dict:
    """A structured description of a PRISM file (what ``twinguard inspect`` prints); the built
    size is refused above ``max_states``."""
    from ._model import build, check_structure_defined

    path = str(path)
    raw = parse_program(path)
    prog = define_constants(raw, constants or {}, path)
    defaulted = defaults_of(raw, path, constants)
    consts = []
    for c in raw.constants:
        given = (constants or {}).get(c.name, defaulted.get(c.name))
        entry = {
            "name": c.name,
            "type": str(c.type),
            "defined": bool(c.defined) or given is not None,
            "value": str(c.definition) if c.defined else given,
        }
        if c.name in defaulted:
            entry["default"] = True  # the file's twinguard-default (PRISM and Storm need it set)
        consts.append(entry)
    params = parameter_names(prog)
    # with init ... endinit the variables have no initial values of their own (Storm holds a
    # placeholder, not an expression): the initial states are that block's expression
    block = bool(prog.has_initial_states_expression)

    def variables(integers, booleans) -> list[dict[str, Any]]:  # --const applied: as they are built
        vs = [
            {
                "name": v.name,
                "type": "int",
                "range": [str(v.lower_bound_expression), str(v.upper_bound_expression)],
                "init": None if block else str(v.initial_value_expression),
            }
            for v in integers
        ]
        return vs + [
            {"name": v.name, "type": "bool", "range": None, "init": None if block else str(v.initial_value_expression)}
            for v in booleans
        ]

    modules = [
        {"name": m.name, "variables": variables(m.integer_variables, m.boolean_variables), "commands": len(m.commands)}
        for m in prog.modules
    ]
    out: dict[str, Any] = {
        "file": path,
        "type": str(raw.model_type).split(".")[-1].lower(),
        "constants": consts,
        "parameters": params,
        "globals": variables(prog.global_integer_variables, prog.global_boolean_variables),
        "modules": modules,
        "labels": [{"name": lab.name, "expression": str(lab.expression)} for lab in raw.labels],  # as written
        "reward_structures": [r.name for r in raw.reward_models],
        "size": None,
    }
    if block:
        out["initial_states"] = str(prog.initial_states_expression)
    if with_size:
        check_structure_defined(prog, path, otherwise="describe the file without building it: --no-build")
        built = build(path, constants, program=prog)
        if max_states is not None and built.size["states"] > max_states:
            from twinguard.verifier.core.errors import LimitError

            raise LimitError(
                f"the model has {built.size['states']:,} states, more than --max-states {max_states:,}",
                file=path,
                hint="raise --max-states, or inspect with --no-build",
            )
        out["size"] = {**built.size, "parametric": built.is_parametric, "build_seconds": round(built.build_seconds, 4)}
    return out
