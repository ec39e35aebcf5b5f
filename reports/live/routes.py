"""The live page's HTTP routes: read-only, fixed, and strict about what they serve.

=================================  ==============================================================
``GET /``                          the folder's page: a mission, or the list of a campaign / sweep
``GET /mission/REL``               the page of the mission log REL inside the folder
``GET /campaign/REL``              the list of the campaign folder REL inside a sweep
``GET /static/NAME``               the page's own scripts, style and icon (package data)
``GET /events/log/REL``            Server-Sent Events: every record of the log, then those appended
                                   (and, for the folder's own mission, its policy maps)
``GET /events/explanations/``      Server-Sent Events: the crash paths of each step explanation
                                   beside the folder's mission log, as each file appears
``GET /events/folder/REL``         Server-Sent Events: the listing, again whenever it changes
``GET /files/REL``                 a file of the folder (policy maps, figures: by suffix only)
=================================  ==============================================================

Only GET and HEAD are answered; any other method gets 405. A path that leads outside the folder is
refused (403), anything not listed is 404. Every answer carries a Content-Security-Policy that
allows scripts, styles, images and connections from the server itself only, and nothing inline,
with ``X-Content-Type-Options: nosniff``. Bound to loopback, the server answers only requests
addressed to a loopback name (a page elsewhere cannot reach it through a rebound DNS name).

An event stream replays the log from its first line -- a late or reloading browser gets the whole
mission so far -- or from after the line a reconnecting browser names in ``Last-Event-ID``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import quote, unquote, urlsplit

from twinguard.verifier.core.jsonread import loads

from .explanations import Explanations
from .follow import LogFollower
from .site import MISSION, Listings, Refused, Site

if TYPE_CHECKING:
    from .server import LiveHTTPServer

ASSETS_DIR = Path(__file__).resolve().parent / "assets"
ASSETS = {
    "mission.html": "text/html; charset=utf-8",
    "folder.html": "text/html; charset=utf-8",
    "live.css": "text/css; charset=utf-8",
    "svg.js": "text/javascript; charset=utf-8",
    "charts.js": "text/javascript; charset=utf-8",
    "map.js": "text/javascript; charset=utf-8",
    "mission.js": "text/javascript; charset=utf-8",
    "folder.js": "text/javascript; charset=utf-8",
    "icon.svg": "image/svg+xml",
}
CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self'; connect-src 'self'; "
    "base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)
HEADERS = {
    "Content-Security-Policy": CSP,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "X-Frame-Options": "DENY",
    "Cross-Origin-Resource-Policy": "same-origin",
    "Cache-Control": "no-store",
}
POLL = 0.2  # seconds between looks at a followed log
KEEP_ALIVE = 15.0  # seconds: a comment on a quiet stream (a gone browser is noticed)
LISTING_POLL = 1.0
MAX_POLICY_BYTES = 64 * 1024 * 1024  # a larger policy map is named in the stream, not sent


class Handler(BaseHTTPRequestHandler):
    """One request; the server (:class:`twinguard.reports.live.server.LiveHTTPServer`) carries
    the site, its listings, the allowed Host names and the stop flag."""

    server: LiveHTTPServer
    server_version = "twinguard-live"
    protocol_version = "HTTP/1.1"
    timeout = 30  # seconds a read or write may wait (a stalled browser does not hold a thread)
    _sent_at = 0.0  # when the stream last sent anything (time.monotonic)

    # -- answers --
    def version_string(self) -> str:
        return self.server_version

    def end_headers(self) -> None:
        for k, v in HEADERS.items():
            self.send_header(k, v)
        super().end_headers()

    def log_message(self, format, *args) -> None:
        return  # a page's requests are not the mission's output

    def __getattr__(self, name: str):
        if name.startswith("do_"):  # every method but GET and HEAD
            return self._not_allowed
        raise AttributeError(name)

    def _not_allowed(self) -> None:
        self._plain(405, "only GET and HEAD are answered: the live page is read-only", allow=True)

    def _plain(self, status: int, text: str, *, allow: bool = False) -> None:
        body = (text + "\n").encode("utf-8")
        self.send_response(status)
        self.send_header("Content-Type", "text/plain; charset=utf-8")
        self.send_header("Content-Length", str(len(body)))
        if allow:
            self.send_header("Allow", "GET, HEAD")
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _bytes(self, body: bytes, kind: str) -> None:
        self.send_response(200)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    # -- routing --
    def do_HEAD(self) -> None:
        self.do_GET()

    def do_GET(self) -> None:
        allowed = self.server.allowed_hosts
        if allowed is not None and (self.headers.get("Host") or "").lower() not in allowed:
            self._plain(421, "this server answers only requests addressed to it on loopback")
            return
        try:
            path = unquote(urlsplit(self.path).path, errors="strict")
        except ValueError:  # a percent escape that is not UTF-8
            self._plain(400, "the path is not UTF-8")
            return
        site: Site = self.server.site
        try:
            if path == "/":
                self._asset("mission.html" if site.kind == MISSION else "folder.html")
            elif path.startswith("/mission/"):
                site.mission_log(path[len("/mission/") :])
                self._asset("mission.html")
            elif path.startswith("/campaign/"):
                site.campaign(path[len("/campaign/") :])
                self._asset("folder.html")
            elif path.startswith("/static/"):
                self._asset(path[len("/static/") :])
            elif path.startswith("/events/log/"):
                self._log_events(site, path[len("/events/log/") :])
            elif path == "/events/explanations/":
                self._explanation_events(site)
            elif path.startswith("/events/folder/"):
                self._listing_events(site, path[len("/events/folder/") :])
            elif path.startswith("/files/"):
                file, kind = site.file(path[len("/files/") :])
                self._bytes(file.read_bytes(), kind)
            else:
                self._plain(404, "not found")
        except Refused as e:
            self._plain(e.status, str(e))
        except OSError as e:
            if not isinstance(e, (BrokenPipeError, ConnectionResetError, TimeoutError)):
                self._plain(404, f"cannot read it ({e.strerror or e})")

    def _asset(self, name: str) -> None:
        kind = ASSETS.get(name)
        if kind is None:
            raise Refused(404, "not found")
        self._bytes((ASSETS_DIR / name).read_bytes(), kind)

    # -- event streams --
    def _send(self, text: str) -> None:
        self.wfile.write(text.encode("utf-8"))
        self.wfile.flush()
        self._sent_at = time.monotonic()

    def _event(self, kind: str, data: str, ident: int | None = None) -> None:
        head = f"id: {ident}\n" if ident is not None else ""
        self._send(f"{head}event: {kind}\ndata: {data}\n\n")

    def _closed(self, message: str) -> None:
        self._event("closed", json.dumps({"message": message}))

    def _last_event_id(self) -> int:
        text = (self.headers.get("Last-Event-ID") or "").strip()
        return int(text) if text.isdigit() and len(text) < 12 else 0

    def _stream(self, retry_ms: int, poll: float, look: Callable[[bool], bool | None]) -> None:
        """Answer with an event stream (headers only for HEAD) and run it: ``look(stopping)`` sends
        what is new and returns None once it has sent the stream's last event, else whether it
        found nothing (then the stream waits ``poll`` seconds, or until the server stops).
        ``stopping`` is read before the look, so what was there by then is sent. A stream quiet for
        KEEP_ALIVE seconds gets a comment (a gone browser is noticed)."""
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream; charset=utf-8")
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True
        if self.command == "HEAD":
            return
        stop = self.server.stopping
        with self.server.streaming():
            self._send(f"retry: {retry_ms}\n\n")
            while True:
                idle = look(stop.is_set())
                if idle is None:
                    return
                if time.monotonic() - self._sent_at > KEEP_ALIVE:
                    self._send(": still here\n\n")
                if idle:
                    stop.wait(poll)

    def _log_events(self, site: Site, rel: str) -> None:
        """Every record of the log after the line ``Last-Event-ID`` names, then each one appended
        (and the folder's own mission's policy maps), until the log ends (its summary), breaks, is
        rewritten, or the server stops."""
        log = site.mission_log(rel)
        after = self._last_event_id()
        follower = LogFollower(log)
        policies = _Policies(site, log.parent) if log == site.log else None
        hello = json.dumps({"log": site.rel(log), "name": log.name})

        def look(stopping: bool) -> bool | None:
            nonlocal hello
            if hello:
                self._event("hello", hello)
                hello = ""
            got = follower.poll()
            for r in got:
                if r.line > after:
                    self._event("record", r.text, r.line)
            for data in policies.changed() if policies else ():
                self._event("policy", data)
            if follower.problem:
                self._event("problem", json.dumps({"message": follower.problem}))
            elif follower.reset:
                self._event("reset", json.dumps({"message": f"{log.name} was rewritten"}))
            elif follower.finished:
                self._event("end", json.dumps({"message": "the mission is over"}))
            elif stopping:
                self._closed("the server stopped (the mission's process ended)")
            else:
                return not got
            return None

        self._stream(1000, POLL, look)

    def _explanation_events(self, site: Site) -> None:
        """Each step explanation beside the folder's mission log, new or rewritten, until the server
        stops -- past the mission's end: `twinguard explain RUN --step T` may add one to a stored
        run."""
        log = site.mission_log("")  # the folder's own mission (404 for a campaign or sweep)
        explanations = Explanations(site, log.parent)

        def look(stopping: bool) -> bool | None:
            for data in explanations.changed():
                self._event("explanation", data)
            if stopping:
                self._closed("the server stopped")
                return None
            return True

        self._stream(1000, POLL, look)

    def _listing_events(self, site: Site, rel: str) -> None:
        """The listing of the campaign folder ``rel``, and again whenever it changes, until the
        server stops."""
        site.campaign(rel)
        listings: Listings = self.server.listings
        last: str | None = None  # the listing sent last

        def look(stopping: bool) -> bool | None:
            nonlocal last
            text: str | None
            try:
                with self.server.listing_lock:
                    doc = listings.listing(rel)
                text = json.dumps(doc, ensure_ascii=False, allow_nan=False, default=str)
            except (OSError, ValueError):  # a file changing as it is read: looked at again next time
                text = last
            if text is not None and text != last:
                self._event("listing", text)
                last = text
            if stopping:
                self._closed("the server stopped")
                return None
            return True

        self._stream(2000, LISTING_POLL, look)


class _Policies:
    """The policy maps beside a mission's log (``policy_*.json``), each sent whole in the stream
    once, then again when the monitor rewrites it: the page has a map as soon as the stream names
    it, even when the server stops right after (the mission is over)."""

    def __init__(self, site: Site, folder: Path):
        self.site, self.folder = site, folder
        self._seen: dict[str, tuple[int, int]] = {}

    def changed(self) -> list[str]:
        """The event data of every map that is new or rewritten since the last call."""
        out = []
        for p in sorted(self.folder.glob("policy_*.json")):
            try:
                st = p.stat()
                stamp = (st.st_size, st.st_mtime_ns)
                if self._seen.get(p.name) == stamp:
                    continue
                if st.st_size > MAX_POLICY_BYTES:
                    doc = None  # too large to draw in a page: named, not sent
                else:
                    doc = loads(p.read_text(encoding="utf-8"))
                href = "/files/" + quote(self.site.rel(p))
            except (OSError, ValueError, RecursionError):
                continue  # being replaced, or not a map: looked at again at the next poll
            self._seen[p.name] = stamp
            data = {"name": p.name, "href": href, "mtime": st.st_mtime, "size": st.st_size, "doc": doc}
            out.append(json.dumps(data, ensure_ascii=False, separators=(",", ":"), allow_nan=False))
        return out
