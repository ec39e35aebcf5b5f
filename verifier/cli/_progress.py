"""What the commands tell the user while they work, in one place (built on ``rich``).

On a terminal (stderr is a TTY) long work shows a bar sized to the real work and verdicts are
coloured; off a terminal (CI logs, pipes, files) every step, mission or stage is one plain line
on stderr, ``[twinguard] LABEL i/N: message``, and nothing is coloured. ``NO_COLOR`` (any
non-empty value) turns colour off everywhere. stdout carries only results.

The API (every command, campaign included, uses only this)::

    @output_options                      # adds -q/--quiet and -v/--verbose to a command
    say("building the model")            # a stage: one line on stderr (not with --quiet)
    detail("Storm took 0.4 s")           # only with --verbose
    warn("ALERT t=3: ...")               # always, even with --quiet (alerts, notes that matter)
    with progress(total, "flying uav_delivery", unit="step") as bar:
        bar.advance("t=1 gentle_east")   # one unit of work done (a line off a terminal)
    with progress(total, "20 missions", lines=20) as bar:  # off a terminal: about 20 lines in all
        bar.advance("...", n=3)          # a line at the first unit and each 1/20 of the work
        bar.advance("seed 4: goal", n=0, line=True)   # a line whatever the count
        bar.note("ALERT t=1: ...")       # a message above the bar (kept with --quiet)
        bar.resize(40)                   # the real amount of work, once it is known
    click.echo(verdict_style("Verdict: HOLDS ..."))   # colour on a terminal stdout only

``-q`` hides progress and stages, ``-v`` also prints every step's message on a terminal and the
details; errors (``error: ...``) are printed by :mod:`._common` whatever the level.
"""

from __future__ import annotations

import io
import os
import re
import sys
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal

import click

if TYPE_CHECKING:
    from rich.progress import Progress as Bar

QUIET, NORMAL, VERBOSE = 0, 1, 2
_level = NORMAL

__all__ = [
    "QUIET",
    "NORMAL",
    "VERBOSE",
    "output_options",
    "set_verbosity",
    "verbosity",
    "colour_enabled",
    "interactive",
    "say",
    "detail",
    "warn",
    "progress",
    "Progress",
    "verdict_style",
]


# -- verbosity ----------------------------------------------------------------------------------


def set_verbosity(level: int) -> None:
    global _level
    _level = level


def verbosity() -> int:
    return _level


def _set_quiet(ctx, param, value):
    set_verbosity(QUIET if value else NORMAL)  # eager: runs first, so every invocation starts here
    return value


def _set_verbose(ctx, param, value):
    if value:
        if _level == QUIET:
            raise click.BadParameter("--verbose and --quiet contradict each other", ctx=ctx, param=param)
        set_verbosity(VERBOSE)
    return value


def output_options(f):
    """``-q/--quiet`` and ``-v/--verbose`` on a command (they set the level for this run)."""
    f = click.option(
        "-v",
        "--verbose",
        is_flag=True,
        expose_value=False,
        callback=_set_verbose,
        help="Say more: every step's message and details of each stage, on stderr.",
    )(f)
    return click.option(
        "-q",
        "--quiet",
        is_flag=True,
        expose_value=False,
        is_eager=True,
        callback=_set_quiet,
        help="No progress and no stage lines on stderr (alerts and errors still show).",
    )(f)


# -- terminals and colour -----------------------------------------------------------------------


def _no_color() -> bool:
    return os.environ.get("NO_COLOR", "") != ""


def _is_tty(stream) -> bool:
    try:
        return bool(stream.isatty()) and os.environ.get("TERM") != "dumb"
    except (AttributeError, ValueError):
        return False


def interactive() -> bool:
    """Is stderr a terminal (bars) rather than a log or a pipe (plain lines)?"""
    return _is_tty(sys.stderr)


def colour_enabled(stream=None) -> bool:
    """Colour only on a terminal, and never under NO_COLOR."""
    return _is_tty(stream if stream is not None else sys.stdout) and not _no_color()


def _console(stream=None):
    from rich.console import Console

    stream = stream if stream is not None else sys.stderr
    tty = _is_tty(stream)
    return Console(
        file=stream,
        force_terminal=tty,
        no_color=_no_color() or not tty,
        highlight=False,
        emoji=False,
        markup=False,
        soft_wrap=True,
        force_jupyter=False,
    )


# -- stage lines --------------------------------------------------------------------------------


def _line(message: str, style: str | None = None) -> None:
    if interactive():
        _console().print(message, style=style)
    else:
        click.echo(f"[twinguard] {message}", err=True)


def say(message: str) -> None:
    """A stage of the work (one line on stderr), unless --quiet."""
    if _level >= NORMAL:
        _line(message, style="dim")


def detail(message: str) -> None:
    """A detail, only with --verbose."""
    if _level >= VERBOSE:
        _line(message, style="dim")


def warn(message: str) -> None:
    """A message that matters whatever the level (an alert, a note about the result)."""
    if interactive():
        _console().print(message, style="yellow")
    else:
        click.echo(message, err=True)


# -- progress -----------------------------------------------------------------------------------


class Progress:
    """A unit-counting progress report; made by :func:`progress`."""

    def __init__(self, total: int | None, label: str, unit: str, lines: int | None = None):
        self.total, self.label, self.unit, self.lines = total, label, unit, lines
        self.done = 0
        self._shown: int | None = None  # the count of the last line off a terminal
        self._bar: Bar | None = None  # on a terminal, while the context runs
        self._task: Any = None  # the bar's task (rich's TaskID)

    # the three calls a command makes
    def advance(self, message: str = "", n: int = 1, *, line: bool = False) -> None:
        """``n`` units done; ``message`` says which (a line of its own off a terminal: each time,
        or with ``lines`` at the first unit, at each ``1/lines`` of the work and when ``line``)."""
        self.done += n
        if _level < NORMAL:
            return
        if self._bar is not None:
            self._bar.update(self._task, completed=self.done, message=message)
            if _level >= VERBOSE and message and (self.lines is None or line):
                self._bar.console.print(f"{self.label} {self._count()}: {message}", style="dim")
        elif self._line_due(line):
            self._shown = self.done
            click.echo(f"[twinguard] {self.label} {self._count()}" + (f": {message}" if message else ""), err=True)

    def _line_due(self, forced: bool) -> bool:
        """Off a terminal: one line per call, or with ``lines`` one per share of the work."""
        if forced or self.lines is None:
            return True
        if self.done <= 0:
            return False
        if self._shown is None:
            return True  # the first unit: the work has started
        share = max(1, -(-(self.total or 0) // self.lines))
        return self.done // share > self._shown // share

    def note(self, message: str) -> None:
        """A message that must be seen (kept with --quiet), printed above the bar."""
        if self._bar is not None:
            self._bar.console.print(message, style="yellow")
        else:
            click.echo(message, err=True)

    def resize(self, total: int | None) -> None:
        """The real amount of work, once known (a mission that reached its goal early)."""
        self.total = total
        if self._bar is not None:
            self._bar.update(self._task, total=total, completed=self.done)

    def start_at(self, done: int) -> None:
        """Work already done before this run (a resumed mission, a resumed campaign)."""
        self.done = done
        if self._bar is not None:
            self._bar.update(self._task, completed=done)

    def _count(self) -> str:
        return f"{self.done}/{self.total}" if self.total is not None else f"{self.done}"

    # the context
    def __enter__(self) -> Progress:
        if _level >= NORMAL and interactive():
            from rich.progress import BarColumn, MofNCompleteColumn, SpinnerColumn, TextColumn, TimeElapsedColumn
            from rich.progress import Progress as Bar
            from rich.table import Column

            # the counts never shrink; the step's message takes what is left, cut with an ellipsis
            self._bar = Bar(
                SpinnerColumn(),
                TextColumn("{task.description}"),
                BarColumn(bar_width=24),
                MofNCompleteColumn(table_column=Column(no_wrap=True)),
                TimeElapsedColumn(table_column=Column(no_wrap=True)),
                TextColumn(
                    "{task.fields[message]}",
                    style="dim",
                    table_column=Column(ratio=1, no_wrap=True, overflow="ellipsis"),
                ),
                console=_console(),
                transient=False,
                expand=True,
            )
            self._bar.__enter__()
            self._task = self._bar.add_task(self.label, total=self.total, completed=self.done, message="")
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> Literal[False]:
        if self._bar is not None:
            if kind is None:  # the work is over: the bar shows what was done, full
                self.total = self.done
                self._bar.update(self._task, total=self.done, completed=self.done)
            self._bar.__exit__(kind, error, trace)
            self._bar = None
        return False


def progress(total: int | None, label: str, unit: str = "step", lines: int | None = None) -> Progress:
    """``with progress(total, label) as bar: ... bar.advance(message)``. ``total`` None: unknown.
    ``lines``: off a terminal, about this many lines over the whole work instead of one per call."""
    return Progress(total, label, unit, lines)


# -- verdicts -----------------------------------------------------------------------------------

_STYLES = (  # first match wins; whole words, case-insensitive
    (r"violated|crash(ed)?|disagreement|failed", "bold red"),
    (r"inconclusive|alerts?|paused|not finished|unfinished", "bold yellow"),
    (r"holds|goal reached|goal|ok", "bold green"),
)


def _style_of(text: str) -> str | None:
    for pattern, style in _STYLES:
        if re.search(rf"\b({pattern})\b", text, re.IGNORECASE):
            return style
    return None


def verdict_style(text: str, verdict: str | None = None, stream=None) -> str:
    """``text`` coloured by its verdict (or ``verdict``, e.g. "holds", "crash") when ``stream``
    (default stdout) is a terminal and NO_COLOR is unset; otherwise ``text`` unchanged."""
    if not colour_enabled(stream):
        return text
    style = _style_of(verdict if verdict is not None else text)
    if style is None:
        return text
    from rich.console import Console

    buf = io.StringIO()
    Console(
        file=buf,
        force_terminal=True,
        color_system="standard",
        width=max(80, len(text) + 1),
        highlight=False,
        markup=False,
        emoji=False,
        soft_wrap=True,
    ).print(text, style=style, end="")
    return buf.getvalue()
