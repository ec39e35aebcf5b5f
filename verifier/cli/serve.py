"""The live page: ``twinguard serve DIR`` (a mission, campaign or sweep folder) and the
``--serve`` option of ``twinguard monitor`` (the mission being flown)."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from pathlib import Path

import click

from . import _progress
from ._common import guarded
from ._main import main

SERVE_HELP = (
    "Serve a live page of the mission while it is flown, on [HOST:]PORT (alone: 127.0.0.1 and a free "
    "port; the URL is printed on stderr); it stops with the mission."
)


def serve_option(f):
    """``--serve [[HOST:]PORT]`` of ``twinguard monitor``."""
    return click.option(
        "--serve",
        "serve_at",
        is_flag=False,
        flag_value="127.0.0.1:0",
        default=None,
        metavar="[HOST:]PORT",
        help=SERVE_HELP,
    )(f)


def _announce(url: str, loopback: bool, what: str) -> None:
    click.echo(f"live page: {url} ({what})", err=True)
    if not loopback:
        _progress.warn(
            "warning: the live page is reachable from the network -- anyone who can reach this "
            "machine can read the mission (bind to 127.0.0.1 to keep it local)"
        )


@contextlib.contextmanager
def live_page(address: str | None, log: Path) -> Iterator[object | None]:
    """The live page of the mission logged to ``log``, served from a child process for the length
    of the block (nothing when ``address`` is None); stopped, its port closed, when the block ends
    -- the mission is over, failed, or Ctrl-C."""
    if address is None:
        yield None
        return
    from twinguard.reports import live

    where = live.parse_address(address, "--serve")
    server = live.start(log.parent, where, log=log)
    try:
        _announce(server.url, where.loopback, "it stops with the mission")
        yield server
    finally:
        server.stop()


@main.command(short_help="Serve a mission, campaign or sweep folder as a live page in the browser.")
@click.argument("folder", type=click.Path(path_type=Path))
@click.option(
    "--port",
    "address",
    default="127.0.0.1:0",
    show_default=True,
    metavar="[HOST:]PORT",
    help="Where to listen (PORT 0: a free one; the URL is printed on stderr). Another host than loopback "
    "makes the page reachable from the network.",
)
@guarded
def serve(folder: Path, address: str) -> None:
    """Serve FOLDER -- the folder of `twinguard monitor` (or its mission log), `twinguard campaign`
    or `twinguard sweep` -- as a page in the browser: a mission's page draws its map, damage,
    posteriors, safety, cost and alerts step by step (with a slider to replay them), a campaign's
    lists its missions, a sweep's its configurations. A mission still being flown by another
    process is followed as its log grows. Read-only; Ctrl-C stops it.

    \b
    Exit codes: 0 stopped (Ctrl-C), 2 bad input (not a run folder, a port in use).
    """
    from twinguard.reports import live

    where = live.parse_address(address, "--port")
    site = live.open_site(folder)
    stop = threading.Event()
    server = live.bind(site, where, stop)
    _announce(where.url(server.server_port), where.loopback, f"{site.kind} {folder}; Ctrl-C stops it")
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        live.serve(server)
    except KeyboardInterrupt:
        pass
    click.echo("live page stopped", err=True)
