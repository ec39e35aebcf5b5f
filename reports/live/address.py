"""Where the live page listens: ``[HOST:]PORT`` as the command line gives it, and whether that
address can be reached from other machines."""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass

from twinguard.verifier.core.errors import UsageError

LOOPBACK = "127.0.0.1"
ANY_PORT = 0  # the system picks a free port (the real one is printed)


@dataclass(frozen=True)
class Address:
    host: str
    port: int

    @property
    def ipv6(self) -> bool:
        return ":" in self.host

    @property
    def loopback(self) -> bool:
        """Only this machine can connect (127.0.0.0/8, ::1, localhost)."""
        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:  # a host name: it may resolve to any interface
            return False

    def url(self, port: int | None = None) -> str:
        host = f"[{self.host}]" if self.ipv6 else self.host
        if self.host in ("0.0.0.0", "::"):  # every interface: this machine reaches it on loopback
            host = "127.0.0.1" if self.host == "0.0.0.0" else "[::1]"
        return f"http://{host}:{self.port if port is None else port}/"


def parse_address(text: str | None, option: str = "--port") -> Address:
    """``PORT``, ``HOST:PORT``, ``:PORT`` or ``[IPv6]:PORT`` (None or "": loopback, any free port).
    PORT 0 lets the system choose a free one."""
    if text is None or not str(text).strip():
        return Address(LOOPBACK, ANY_PORT)
    text = str(text).strip()
    host, port = LOOPBACK, text
    if text.startswith("["):
        close = text.find("]")
        if close < 0 or not text[close + 1 :].startswith(":"):
            raise UsageError(f"{option} {text}: write an IPv6 address as [ADDRESS]:PORT, e.g. [::1]:8000")
        host, port = text[1:close], text[close + 2 :]
    elif ":" in text:
        host, _, port = text.rpartition(":")
        host = host or LOOPBACK
        if ":" in host:
            raise UsageError(f"{option} {text}: write an IPv6 address in brackets, e.g. [::1]:8000")
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        hint = "give [HOST:]PORT, e.g. 8000 or 127.0.0.1:8000; 0 picks a free port"
        if option == "--serve":  # `monitor --serve SCENARIO` takes the scenario as the address
            hint += "; a bare --serve takes the word after it as its value, so put SCENARIO first"
        raise UsageError(f"{option} {text}: {port!r} is not a port number (0-65535)", hint=hint)
    if not host or any(c.isspace() or c in "/?#@" for c in host):
        raise UsageError(f"{option} {text}: {host!r} is not a host name or address")
    return Address(host, int(port))
