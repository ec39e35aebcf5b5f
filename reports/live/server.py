"""The live page's server: the standard library's ``http.server.ThreadingHTTPServer`` (one thread a
request; an event stream holds its thread while the browser watches), bound to one address and
stopped by a flag.

The standard library serves: the server answers a handful of fixed GET routes on loopback for one
or a few browsers, and pushes Server-Sent Events, which are plain chunks of text on a response
that stays open -- no framework, WebSocket or event loop is needed, and nothing is added to
twinguard's dependencies.
"""

from __future__ import annotations

import contextlib
import errno
import socket
import socketserver
import threading
import time
from collections.abc import Iterator
from http.server import ThreadingHTTPServer

from twinguard.verifier.core.errors import UsageError

from .address import Address
from .routes import Handler
from .site import Listings, Site

JOIN_SECONDS = 10.0  # how long stopping waits for a stream that cannot write (a stalled browser)


class LiveHTTPServer(ThreadingHTTPServer):
    """A ThreadingHTTPServer carrying what the handlers read: the site, its listings, the Host
    names it answers (None: any) and the stop flag. Its threads are daemons -- a browser's idle
    keep-alive connection does not hold the process -- and :func:`serve` waits, when it stops,
    for the event streams alone (:meth:`streaming`), which end within a poll of the flag."""

    daemon_threads = True

    def __init__(self, address: Address, site: Site, stopping: threading.Event):
        self.address_family = socket.AF_INET6 if address.ipv6 else socket.AF_INET
        self.site = site
        self.listings = Listings(site)
        self.listing_lock = threading.Lock()
        self.stopping = stopping
        self._streams: set[threading.Thread] = set()
        self._streams_lock = threading.Lock()
        super().__init__((address.host, address.port), Handler)
        port = self.server_address[1]
        if address.loopback:
            names = {"127.0.0.1", "localhost", "[::1]", f"[{address.host}]" if address.ipv6 else address.host}
            self.allowed_hosts: set[str] | None = {f"{n}:{port}" for n in names}
        else:
            self.allowed_hosts = None

    @contextlib.contextmanager
    def streaming(self) -> Iterator[None]:
        """The block of one event stream: the server waits for it when it stops."""
        me = threading.current_thread()
        with self._streams_lock:
            self._streams.add(me)
        try:
            yield
        finally:
            with self._streams_lock:
                self._streams.discard(me)

    def join_streams(self, seconds: float) -> None:
        """Wait (at most ``seconds``) for the event streams to send their last records and end."""
        end = time.monotonic() + seconds
        with self._streams_lock:
            streams = list(self._streams)
        for t in streams:
            t.join(max(0.0, end - time.monotonic()))

    def server_bind(self) -> None:
        # the TCP server's bind, without HTTPServer's name lookup of the host (a DNS query)
        socketserver.TCPServer.server_bind(self)
        self.server_name, self.server_port = str(self.server_address[0]), int(self.server_address[1])


def bind(site: Site, address: Address, stopping: threading.Event) -> LiveHTTPServer:
    """A server listening on ``address`` (port 0: a free one; the real one is ``server_port``); a
    port in use or an address that is not this machine's is a UsageError (exit 2)."""
    shown = f"[{address.host}]:{address.port}" if address.ipv6 else f"{address.host}:{address.port}"
    try:
        return LiveHTTPServer(address, site, stopping)
    except OSError as e:
        hint = "choose another port (0 picks a free one)"
        if e.errno not in (None, errno.EADDRINUSE, errno.EACCES):  # the host is not this machine's
            hint = "give an address of this machine, e.g. 127.0.0.1 (loopback) or 0.0.0.0 (every interface)"
        raise UsageError(f"cannot listen on {shown}: {e.strerror or e}", hint=hint) from None
    except (OverflowError, UnicodeError, ValueError) as e:
        raise UsageError(f"cannot listen on {shown}: {e}") from None


def serve(server: LiveHTTPServer, stop: threading.Event | None = None) -> None:
    """Answer requests until ``stop`` (the server's own flag by default) is set -- or Ctrl-C in
    this thread --, then let every event stream send what its log holds and close, and close the
    port."""
    stop = stop or server.stopping
    accept = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.2}, name="live-accept")
    accept.start()
    try:
        while not stop.wait(0.5):
            pass
    finally:
        stop.set()
        server.stopping.set()
        server.shutdown()
        accept.join()
        server.server_close()  # the port is closed: no new request
        server.join_streams(JOIN_SECONDS)  # a stream stuck writing to a stalled browser is given up on
