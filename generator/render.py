"""Sandboxed rendering of the PRISM templates in ``models/``. Needs no stormpy."""

from __future__ import annotations

import os
import re
from pathlib import Path

import jinja2
from jinja2.sandbox import SandboxedEnvironment

from twinguard.verifier.core import contract, defaults
from twinguard.verifier.core.errors import TemplateError, UsageError
from twinguard.verifier.core.files import check_no_symlink, is_generated, write_text

from ._toml import IDENTIFIER
from .properties import Settings, render_properties
from .scenario import Scenario, models_dir


def _identifier(value: object) -> str:
    """Jinja filter: refuse anything that is not a plain PRISM identifier."""
    if not isinstance(value, str) or not IDENTIFIER.match(value):
        raise TemplateError(f"{value!r} is not a valid PRISM identifier")
    return value


def environment(template_dir: Path | None = None) -> SandboxedEnvironment:
    env = SandboxedEnvironment(
        loader=jinja2.FileSystemLoader(str(template_dir or models_dir())),
        undefined=jinja2.StrictUndefined,
        autoescape=False,
        keep_trailing_newline=True,
        trim_blocks=False,
        lstrip_blocks=False,
    )
    env.filters["ident"] = _identifier
    env.globals["action"] = contract.uav_action  # the contract's action names, never spelt here
    env.globals["default_constant"] = defaults.declaration  # an undefined constant with its default
    return env


def _check_context(scenario: Scenario) -> None:
    for m in scenario.manoeuvres:
        _identifier(m.name)
        _identifier(m.parameter)
    for p in scenario.parameters:
        _identifier(p)
    # the templates name the costs cost_NAME and failure_cost (their cost_constants macro)
    clash = sorted(({f"cost_{m.name}" for m in scenario.manoeuvres} | {"failure_cost"}) & set(scenario.parameters))
    if clash:
        raise TemplateError(
            f"parameter {clash[0]} has the name of a cost constant of the model",
            hint="rename the parameter: the model names its costs cost_MANOEUVRE and failure_cost",
        )


def render_model(scenario: Scenario, template_dir: Path | None = None) -> str:
    """The parametric PRISM program of a scenario (parameters left as undefined constants)."""
    _check_context(scenario)
    env = environment(template_dir)
    try:
        template = env.get_template(scenario.template)
        text = template.render(**scenario.context())
    except jinja2.TemplateNotFound as e:
        raise TemplateError(
            f"template {e.name!r} not found in {template_dir or models_dir()}",
            hint="the scenario's [scenario] model names the template",
        ) from None
    except jinja2.UndefinedError as e:
        raise TemplateError(
            f"template {scenario.template}: {e.message}", hint="the scenario lacks a value the template needs"
        ) from None
    except jinja2.TemplateSyntaxError as e:
        raise TemplateError(f"template syntax error: {e.message}", file=e.filename, line=e.lineno) from None
    except jinja2.exceptions.SecurityError as e:
        raise TemplateError(f"template {scenario.template} attempted an unsafe operation: {e}") from None
    # tidy: no runs of blank lines
    return re.sub(r"\n{3,}", "\n\n", text)


def model_files(scenario: Scenario, settings: Settings | None = None) -> dict[str, str]:
    """A scenario's NAME.prism and NAME.props (carrying ``settings``, by default the scenario's
    own): file name -> text, nothing written."""
    return {
        f"{scenario.name}.prism": render_model(scenario),
        f"{scenario.name}.props": render_properties(scenario, settings),
    }


def write_model(
    scenario: Scenario, out_dir: Path, *, force: bool = False, settings: Settings | None = None
) -> tuple[Path, Path]:
    """Write NAME.prism and NAME.props (carrying ``settings``, by default the scenario's own) into
    ``out_dir`` (:func:`write_model_files`); return both paths."""
    prism, props = write_model_files(out_dir, model_files(scenario, settings), force=force)
    return prism, props


def write_model_files(out_dir: Path, files: dict[str, str], *, force: bool = False) -> list[Path]:
    """Write rendered files (:func:`model_files`) into ``out_dir``; their paths, in order.

    Each file is written atomically and never through a symbolic link. An existing NAME.prism or
    NAME.props that twinguard did not generate (its first line is not ``// twinguard: ...``) is not
    replaced -- a UsageError, before either file is written -- unless ``force``. So ``generate -o .``
    (the current folder) needs no empty folder: only these two files are checked."""
    out_dir = Path(out_dir)
    texts = {out_dir / name: text for name, text in files.items()}
    for path in texts:
        check_no_symlink(path)  # refused even with force, before anything is written
        if not force and os.path.lexists(path) and not is_generated(path):
            raise UsageError(
                f"{path} exists and was not written by twinguard",
                hint="choose another folder (-o), or pass --force to replace it",
            )
    for path, text in texts.items():
        write_text(path, text)
    return list(texts)
