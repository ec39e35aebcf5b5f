"""PRISM programs: parse a file, define constants, parse properties, describe a program (what
``twinguard inspect`` shows)."""

from __future__ import annotations

import re
from pathlib import Path

import stormpy

from verifier.core.errors import ModelError, UsageError

from ._log import STORM_ERRORS, locate_identifier, storm_log, storm_message


def parse_program(path: str | Path):
    """Parse a PRISM MDP file; syntax errors come out as ``file:line:col: message``."""
    path = str(path)
    if not Path(path).is_file():
        raise ModelError("no such PRISM file", file=path)
    try:
        Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ModelError(f"cannot read the PRISM file: {e}", file=path) from None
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
            detail = " ".join(m.group(3).split())
            raise ModelError(f"syntax error: {detail}", file=path, line=int(m.group(1)), column=int(m.group(2)))
        m = re.search(r"line (\d+)", msg)
        line, col = (int(m.group(1)), None) if m else locate_identifier(path, msg)
        raise ModelError(msg, file=path, line=line, column=col)
    kind = str(prog.model_type).split(".")[-1]
    if kind != "MDP":
        raise ModelError(f"twinguard verifies MDPs; this program is a {kind}",
                         file=path, hint="declare the model type 'mdp'")
    return prog


def define_constants(prog, constants: dict[str, str], file: str):
    """Substitute the given constants; unknown names are an error."""
    if not constants:
        return prog
    known = {c.name for c in prog.constants}
    unknown = sorted(set(constants) - known)
    if unknown:
        raise UsageError(f"--const names unknown constant(s) {', '.join(unknown)}",
                         hint=f"the model's constants: {', '.join(sorted(known)) or 'none'}")
    spec = ",".join(f"{k}={v}" for k, v in constants.items())
    with storm_log() as log:
        try:
            prog, _ = stormpy.instantiate_constants(prog, spec)
            err = None
        except STORM_ERRORS as e:
            err = e
    if err is not None:
        raise UsageError(f"cannot set constants {spec}: {storm_message(err, log['text'])}", hint=file)
    return prog


def parse_property(text: str, prog, *, what: str = "property"):
    """Exactly one property, parsed against the program (its labels, variables, reward names)."""
    with storm_log() as log:
        try:
            props = stormpy.parse_properties(text, prog)
            err = None
        except STORM_ERRORS as e:
            err, props = e, []
    if err is not None:
        raise UsageError(f"invalid {what} {text!r}: {storm_message(err, log['text'])}")
    if len(props) != 1:
        raise UsageError(f"{what} {text!r} must be exactly one property, got {len(props)}")
    return props[0]


def program_variables(prog) -> list[str]:
    """The program's variable names: globals first, then each module's, integers before booleans."""
    names = [v.name for v in prog.global_integer_variables] + [v.name for v in prog.global_boolean_variables]
    for m in prog.modules:
        names += [v.name for v in m.integer_variables] + [v.name for v in m.boolean_variables]
    return names


def has_labels_and_reward(prog, labels, reward: str) -> bool:
    return all(prog.has_label(lab) for lab in labels) and prog.has_reward_model(reward)


def describe(path: str | Path, constants: dict[str, str] | None = None, *, with_size: bool = True) -> dict:
    """A structured description of a PRISM file (what ``twinguard inspect`` prints)."""
    from ._model import build

    path = str(path)
    raw = parse_program(path)
    prog = define_constants(raw, constants or {}, path)
    consts = []
    for c in raw.constants:
        given = (constants or {}).get(c.name)
        consts.append({"name": c.name, "type": str(c.type), "defined": bool(c.defined) or given is not None,
                       "value": str(c.definition) if c.defined else given})
    params = [c.name for c in prog.get_undefined_constants() if str(c.type) == "rational"]
    modules = []
    for m in raw.modules:
        vs = [{"name": v.name, "type": "int", "range": [str(v.lower_bound_expression), str(v.upper_bound_expression)],
               "init": str(v.initial_value_expression)} for v in m.integer_variables]
        vs += [{"name": v.name, "type": "bool", "range": None, "init": str(v.initial_value_expression)}
               for v in m.boolean_variables]
        modules.append({"name": m.name, "variables": vs, "commands": len(m.commands)})
    out = {
        "file": path,
        "type": str(raw.model_type).split(".")[-1].lower(),
        "constants": consts,
        "parameters": params,
        "modules": modules,
        "labels": [{"name": lab.name, "expression": str(lab.expression)} for lab in _with_formulas(raw).labels],
        "reward_structures": [r.name for r in raw.reward_models],
        "size": None,
    }
    if with_size:
        built = build(path, constants)
        out["size"] = {**built.size, "parametric": built.is_parametric,
                       "build_seconds": round(built.build_seconds, 4)}
    return out


def _with_formulas(prog):
    """The program with its formulas substituted (labels then read as plain expressions)."""
    try:
        return prog.substitute_formulas()
    except RuntimeError:
        return prog
