"""The ``twinguard`` command group; the commands register themselves from their modules."""

from __future__ import annotations

import platform

import click

from ._common import closed_stdout

LIBRARIES = ("numpy", "scipy", "pgmpy", "dask", "click", "rich")


def versions() -> list[tuple[str, str]]:
    """(name, version) of twinguard, stormpy with Storm, and the libraries whose numbers it reports."""
    from importlib import metadata

    from twinguard.verifier.core.runs import version

    def of(name: str) -> str:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return "not installed"

    out = [("twinguard", version())]
    try:
        from twinguard.verifier import storm

        v = storm.versions()
        out.append(("stormpy", f"{v['stormpy']} (Storm {v['storm']})"))
    except ImportError as e:  # generate and report work without it
        out.append(("stormpy", f"not importable ({e})"))
    out += [(name, of(name)) for name in LIBRARIES]
    out.append(("python", platform.python_version()))
    return out


def _print_version(ctx, param, value):
    if not value or ctx.resilient_parsing:
        return
    (_, mine), *rest = versions()
    click.echo(f"twinguard {mine}")
    for name, v in rest:
        click.echo(f"  {name:10s} {v}")
    ctx.exit(0)


class _Group(click.Group):
    """Lists every command with its whole first sentence (wrapped, never cut to "..."); a reader
    that closes stdout early (``twinguard --help | head -1``) ends the command quietly (exit 141,
    :func:`._common.closed_stdout`), wherever the write failed -- help, --version or a command."""

    def make_context(self, info_name, args, parent=None, **extra):
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except BrokenPipeError:
            closed_stdout()
            raise  # not reached: closed_stdout exits

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except BrokenPipeError:
            closed_stdout()
            raise  # not reached

    def format_commands(self, ctx, formatter):
        rows = []
        for name in self.list_commands(ctx):
            cmd = self.get_command(ctx, name)
            if cmd is None or cmd.hidden:
                continue
            rows.append((name, cmd.get_short_help_str(limit=500)))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 110})
@click.option(
    "--version",
    is_flag=True,
    expose_value=False,
    is_eager=True,
    callback=_print_version,
    help="Show twinguard's version and those of stormpy/Storm, numpy, scipy, pgmpy, dask; then exit.",
)
def main() -> None:
    """twinguard: risk-aware, formally verified mission planning for digital twins.

    A scenario (a bundled name such as uav_delivery, or a .toml file) is rendered to a parametric
    MDP in PRISM and checked by Storm with sound bounds. `twinguard COMMAND --help` shows each
    command's options, defaults and exit codes.
    """
