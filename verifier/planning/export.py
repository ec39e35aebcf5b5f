"""``twinguard export``: the instantiated model -- or a stored scheduler's induced chain -- in an
explicit format other tools load (Storm's DRN, Graphviz dot, PRISM's explicit files).

The model is a scenario (rendered first) or a PRISM file, built at the values ``verify`` would use:
the scenario's estimator (or ``--estimator``), the generated ``.props`` file's settings beside a
PRISM file, or values given with ``--param`` (and ``--const`` for constants). With a scheduler file
(``scheduler*.json`` of verify) the export is the chain that scheduler induces on the model at those
values, from its start (as ``evaluate`` checks it): the same numbers as evaluate's."""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from twinguard.generator import Scenario, write_model
from twinguard.verifier import storm
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.files import GENERATED, check_no_symlink, is_generated, write_text

from .estimates import estimates_for
from .evaluate import Evaluator
from .stored import read_scheduler
from .verify_options import VerifyOptions, with_settings_of

SUFFIX = {"drn": ".drn", "dot": ".dot"}


@dataclass
class ExportOptions:
    format: str = "drn"
    constants: dict[str, str] = field(default_factory=dict)
    fixed: dict[str, float] = field(default_factory=dict)  # parameter -> value
    estimator: str | None = None  # None: the scenario's (a PRISM file: fixed values or its .props settings)
    alpha: float | None = None
    epsilon: float | None = None
    scheduler: Path | None = None  # export this scheduler's induced chain instead of the MDP
    state: dict | None = None  # from this state (variable -> value) instead of the initial one
    force: bool = False  # replace files twinguard did not write


def _outputs(out: Path, fmt: str, texts: dict[str, str]) -> dict[Path, str]:
    """The files to write: ``out`` itself (drn, dot), or ``out`` as the base name of PRISM's
    explicit files (a given ``.tra`` suffix dropped)."""
    if fmt != "prism-explicit":
        return {out: texts[""]}
    base = out.with_suffix("") if out.suffix == ".tra" else out
    return {base.with_name(base.name + suffix): text for suffix, text in texts.items()}


def _check_targets(paths, force: bool) -> None:
    for path in paths:
        check_no_symlink(path)
        if not force and os.path.lexists(path) and not is_generated(path):
            raise UsageError(
                f"{path} exists and was not written by twinguard export",
                hint="choose another -o, or pass --force to replace it",
            )


def export(source: Scenario | Path, out: Path | None, opts: ExportOptions) -> dict:
    """Write the export (module docstring); returns what was written: the files, the model's size,
    the values it was built at and, for a scheduler, its file."""
    if opts.format not in storm.EXPORT_FORMATS:
        raise UsageError(f"unknown format {opts.format!r}", hint=f"use {', '.join(storm.EXPORT_FORMATS)}")
    scenario = source if isinstance(source, Scenario) else None
    name = source.name if isinstance(source, Scenario) else Path(source).stem
    with tempfile.TemporaryDirectory() as tmp:
        if isinstance(source, Scenario):
            prism, _ = write_model(source, Path(tmp))
        else:
            prism = Path(source)
        program = storm.define_constants(storm.parse_program(prism), opts.constants, str(prism))
        storm.check_structure_defined(program, str(prism))
        parameters = storm.parameter_names(program)
        fixed, estimator = dict(opts.fixed), opts.estimator
        if scenario is None:
            settings_opts, _ = with_settings_of(prism, parameters, VerifyOptions(estimator=estimator, fixed=fixed))
            fixed = settings_opts.fixed
        estimates = estimates_for(
            scenario,
            parameters,
            estimator=estimator,
            alpha=opts.alpha,
            epsilon=opts.epsilon,
            fixed=fixed,
            source=None if scenario else prism.name,
        )
        values = {k: e["value"] for k, e in estimates.items()}
        if opts.scheduler is not None:
            stored = read_scheduler(opts.scheduler)
            evaluator = Evaluator(prism, stored, constants=opts.constants, from_state=opts.state)
            model, _ = evaluator.chain(values)
            program, variables = evaluator.built.program, None
            what = f"the chain {Path(opts.scheduler).name} induces on {name}"
        else:
            built = storm.build(prism, opts.constants, program=program, values=values)
            model = built.model
            if opts.state:
                storm.with_initial_state(model, built.state_index(opts.state, what="--from-state"))
            program, variables, what = built.program, built.variables, f"the MDP of {name}"
        if opts.format == "drn":
            texts = {"": storm.drn_text(model)}
        elif opts.format == "dot":
            texts = {"": storm.dot_text(model)}
        else:
            texts = storm.explicit_texts(model, program, variables)
    at = ", ".join(f"{k}={v!r}" for k, v in values.items()) or "no parameters"
    marker = f"{GENERATED} export of {what} at {at}\n"
    if opts.format in SUFFIX:
        texts = {"": marker + texts[""]}
    target = Path(out) if out is not None else Path(f"{name}{'-chain' if opts.scheduler else ''}")
    if out is None and opts.format in SUFFIX:
        target = target.with_suffix(SUFFIX[opts.format])
    files = _outputs(target, opts.format, texts)
    _check_targets(files, opts.force)
    for path, text in files.items():
        write_text(path, text)
    return {
        "files": [str(p) for p in files],
        "format": opts.format,
        "model": name,
        "what": what,
        "values": values,
        "states": model.nr_states,
        "transitions": model.nr_transitions,
        "choices": model.nr_choices,
        "scheduler": str(opts.scheduler) if opts.scheduler else None,
    }
