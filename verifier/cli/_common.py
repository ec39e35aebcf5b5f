"""What every command shares: errors as ``error: ...`` with their exit code, the parsers of
NAME=VALUE options, the scenario argument, the options several commands take alike (``-o/--out``,
``--json``, ``--q-gen/--q-agg/--param``) and the run folder of one invocation."""

from __future__ import annotations

import contextlib
import functools
import math
import os
import shutil
import sys
import traceback
from pathlib import Path

import click

from twinguard.verifier.core.errors import TwinguardError, UsageError
from twinguard.verifier.core.options import (
    BYTES_PER_STATE,
    DEFAULT_MAX_STATES,
    DEFAULT_TIME_LIMIT,
    PRISM_SUFFIXES,
    probability_problem,
)

CLOSED_STDOUT = 141  # 128 + SIGPIPE: what a shell reports for a writer whose reader went away


def fail(message: str, code: int) -> None:
    click.echo(f"error: {message}", err=True)
    sys.exit(code)


def closed_stdout() -> None:
    """The reader closed stdout (``twinguard scenarios | head -1``): its choice, not an error. Exit
    quietly with 141, as a writer killed by SIGPIPE does (no verdict is claimed), and point stdout at
    /dev/null so that Python's flush at exit has nowhere to fail ("Exception ignored ...")."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # no stdout descriptor at all: nothing left to flush
        pass
    sys.exit(CLOSED_STDOUT)


def guarded(fn):
    """Turn every twinguard error into ``error: ...`` on stderr and its exit code; no tracebacks."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            try:
                return fn(*args, **kwargs)
            finally:  # what is still buffered fails here, inside the handlers, not at exit
                sys.stdout.flush()
        except BrokenPipeError:
            closed_stdout()
        except TwinguardError as e:
            fail(str(e), e.exit_code)
        except click.exceptions.Exit:
            raise
        except KeyboardInterrupt as e:  # a command may say what the interrupted run left (how to resume)
            fail(str(e.args[0]) if e.args and isinstance(e.args[0], str) else "interrupted", 130)
        except OSError as e:  # an output folder that cannot be written, a file that cannot be read
            where = f"{e.filename}: " if e.filename else ""
            fail(f"{where}{e.strerror or e}", 2)
        except Exception as e:  # an internal fault: say so, keep the traceback out of the way
            if os.environ.get("TWINGUARD_DEBUG"):
                traceback.print_exc()
            fail(f"internal error ({type(e).__name__}: {e}); rerun with TWINGUARD_DEBUG=1 for details", 4)

    return wrapper


def pairs(values: tuple[str, ...], option: str) -> dict[str, str]:
    """NAME=VALUE items (repeatable, or comma separated) as a dict."""
    out = {}
    for v in values:
        for part in v.split(","):
            if not part.strip():
                continue
            if "=" not in part:
                raise UsageError(f"{option} takes NAME=VALUE, got {part!r}")
            k, val = part.split("=", 1)
            out[k.strip()] = val.strip()
    return out


def probabilities(items: dict[str, str], option: str) -> dict[str, float]:
    out = {}
    for k, v in items.items():
        try:
            out[k] = float(v)
        except ValueError:
            raise UsageError(f"{option} {k}={v}: {v!r} is not a number") from None
        if not 0.0 <= out[k] <= 1.0:
            raise UsageError(f"{option} {k}={v}: a damage probability must lie in [0, 1]")
        problem = probability_problem(out[k])
        if problem:
            raise UsageError(f"{option} {k}={v}: {problem}")
    return out


class Probability(click.FloatRange):
    """A damage probability option: a number in [0, 1] that Storm can read (core.options:
    probability_problem refuses a subnormal one), the same rule as --param's and every library
    entry's."""

    def __init__(self) -> None:
        super().__init__(0, 1)

    def convert(self, value, param, ctx):
        v = super().convert(value, param, ctx)
        problem = probability_problem(v)
        if problem:
            self.fail(problem, param, ctx)
        return v


PROBABILITY = Probability()


def betas(items: dict[str, str], option: str):
    from twinguard.verifier.core.risk import Beta

    out = {}
    for k, v in items.items():
        parts = v.split(":")
        try:
            a, b = (float(x) for x in parts)
        except ValueError:
            raise UsageError(f"{option} {k}={v}: write the Beta parameters as A:B, e.g. {k}=2:66") from None
        if not (a > 0 and b > 0 and math.isfinite(a) and math.isfinite(b)):
            raise UsageError(f"{option} {k}={v}: Beta parameters must be finite and > 0")
        out[k] = Beta(a, b)
    return out


def integers(items: dict[str, str], option: str) -> dict[str, int]:
    out = {}
    for k, v in items.items():
        try:
            out[k] = int(v)
        except ValueError:
            raise UsageError(f"{option} {k}={v}: {v!r} is not an integer") from None
    return out


def given(name: str) -> bool:
    """Was the option given on the command line (not left at its default)?"""
    return click.get_current_context().get_parameter_source(name) != click.core.ParameterSource.DEFAULT


def max_states_option(f):
    return click.option(
        "--max-states",
        type=click.IntRange(1),
        default=DEFAULT_MAX_STATES,
        show_default=True,
        help="Refuse models with more states (a scenario's estimate is checked before any work).",
    )(f)


def time_limit_option(f):
    return click.option(
        "--time-limit",
        type=click.FloatRange(0, min_open=True),
        default=DEFAULT_TIME_LIMIT,
        show_default=True,
        metavar="SECONDS",
        help="Stop Storm's work after this long (it runs in a child process).",
    )(f)


def isolated(fn, *args, what: str, file: str | None, max_states: int, time_limit: float, **kwargs):
    """Run a one-shot Storm job in a child process under the time limit and a memory budget of
    --max-states x 2 KB: a file that crashes Storm, or grows past the limits, ends in an error
    message (exit 2), never in a signal."""
    from twinguard.verifier import storm

    return storm.run_isolated(
        fn,
        *args,
        what=what,
        file=file,
        seconds=time_limit,
        memory=max_states * BYTES_PER_STATE,
        memory_hint=f"the model grew past about --max-states {max_states:,} states "
        f"({BYTES_PER_STATE} bytes a state); raise --max-states to build it",
        **kwargs,
    )


def force_option(f):
    return click.option(
        "--force",
        is_flag=True,
        help="Write into a folder twinguard did not create, and replace files it did not write "
        "(never through a symbolic link).",
    )(f)


# -- the scenario argument ----------------------------------------------------------------------


def scenario_path(arg: str | None) -> str:
    """What a SCENARIO argument names (the rule: :func:`twinguard.generator.scenario.resolve_scenario_path`)."""
    from twinguard.generator.scenario import resolve_scenario_path

    return str(resolve_scenario_path(arg))


def is_scenario_arg(target: str) -> bool:
    """A .toml file or a bundled name (which wins over a file of that name: see scenario_path)."""
    from twinguard.generator import bundled_scenarios

    return Path(target).suffix == ".toml" or (
        Path(target).suffix not in PRISM_SUFFIXES and target in bundled_scenarios()
    )


def load(arg: str | None):
    """The scenario a SCENARIO argument names (see :func:`scenario_path`), loaded and validated."""
    from twinguard.generator import load_scenario

    return load_scenario(scenario_path(arg))


# -- options several commands share -------------------------------------------------------------


def out_option(help: str, **kw):
    """``-o/--out DIR``: where a command writes (the same name on every command that writes)."""

    def deco(f):
        return click.option(
            "-o", "--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), help=help, **kw
        )(f)

    return deco


def json_option(help: str = "Print the result as JSON on stdout (nothing else goes to stdout)."):
    def deco(f):
        return click.option("--json", "as_json", is_flag=True, help=help)(f)

    return deco


def q_options(f=None, *, instead: str = "overrides the estimator"):
    """``--q-gen``, ``--q-agg`` and ``--param NAME=Q``: damage probabilities in the closed range
    [0, 1], the same for every command that takes them; ``instead`` says what a value given
    replaces (``@q_options(instead="instead of the run's estimates")``)."""

    def deco(f):
        for o in reversed(
            [
                click.option(
                    "--q-gen",
                    type=PROBABILITY,
                    metavar="Q",
                    help=f"Fix q_gen, in [0, 1] ({instead}).",
                ),
                click.option(
                    "--q-agg",
                    type=PROBABILITY,
                    metavar="Q",
                    help=f"Fix q_agg, in [0, 1] ({instead}).",
                ),
                click.option(
                    "--param",
                    "params",
                    multiple=True,
                    metavar="NAME=Q",
                    help="Fix any parameter, in [0, 1] (repeatable, or comma separated).",
                ),
            ]
        ):
            f = o(f)
        return f

    return deco(f) if f is not None else deco


def fixed_values(
    q_gen: float | None, q_agg: float | None, params: tuple[str, ...], prefix: str = ""
) -> dict[str, float]:
    """The values fixed by ``--q-gen/--q-agg/--param`` (``prefix="true-"``: ``--true-q-gen`` ...);
    the same parameter given twice with two different values is refused (never one silently
    dropped)."""
    param_flag = f"--{prefix}param"
    fixed: dict[str, float] = {}
    for v in params:
        item = probabilities(pairs((v,), param_flag), param_flag)
        for k, q in item.items():
            if k in fixed and fixed[k] != q:
                raise UsageError(
                    f"{param_flag} {k} is given twice with different values ({fixed[k]:g} and {q:g})",
                    hint="give each parameter one value",
                )
            fixed[k] = q
    for name, value in (("q_gen", q_gen), ("q_agg", q_agg)):
        if value is None:
            continue
        flag = f"--{prefix}" + name.replace("_", "-")
        if name in fixed and fixed[name] != value:
            raise UsageError(
                f"{flag} {value:g} and {param_flag} {name}={fixed[name]:g} disagree",
                hint=f"give {name} once, with {flag} or with {param_flag}",
            )
        fixed[name] = value
    return fixed


# -- the run folder of one invocation -----------------------------------------------------------


@contextlib.contextmanager
def run_folder_scope(path: Path, kind, *, force: bool = False, inputs=(), keep=None):
    """``prepare_run_folder`` for the length of one run, holding the folder's lock throughout
    (twinguard.verifier.core.locks: a folder another process writes into is refused, naming it). A
    folder this run created is removed again if the run fails before it wrote anything worth keeping
    (``keep(folder)`` says what is; by default nothing of a failed run is): failed runs leave no
    folders behind. Folders that existed before, or that another run holds, are never removed."""
    from twinguard.verifier.core.files import prepare_run_folder
    from twinguard.verifier.core.locks import hold

    existed = os.path.lexists(path)
    folder = prepare_run_folder(path, kind, force=force, inputs=inputs)
    with hold(folder):
        try:
            yield folder
        except BaseException as e:
            if (
                not existed
                and not isinstance(e, (SystemExit, click.exceptions.Exit))
                and not (keep is not None and keep(folder))
            ):
                shutil.rmtree(folder, ignore_errors=True)
            raise
