"""The live page: a mission watched in the browser while it is flown, and any stored run, campaign
or sweep served the same way (``twinguard monitor --serve``, ``twinguard serve DIR``).

A small read-only HTTP server (:mod:`.server`, the standard library's) serves the page -- HTML,
vanilla JavaScript and CSS shipped in ``assets/``, drawing its figures as SVG from the log's JSON, no
network access -- and pushes every record of the mission log to it by Server-Sent Events as the
log is written (:mod:`.follow`). The page shows what the log holds: the server reads nothing but
the served folder (:mod:`.site`), answers fixed GET routes only (:mod:`.routes`) and runs in a
process of its own beside the monitor (:mod:`.process`).
"""

from .address import Address, parse_address
from .follow import LogFollower, Record
from .process import LiveServer, start
from .server import LiveHTTPServer, bind, serve
from .site import Site, open_site

__all__ = [
    "Address",
    "parse_address",
    "LogFollower",
    "Record",
    "LiveServer",
    "start",
    "LiveHTTPServer",
    "bind",
    "serve",
    "Site",
    "open_site",
]
