"""A TOML document that knows where its fields are: every scenario error names the file, the line
and the field."""

from __future__ import annotations

import math
import re
import tomllib
from typing import Any

from twinguard.verifier.core.errors import ScenarioError

IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
# PRISM keywords and names twinguard reserves in its templates.
RESERVED = frozenset(
    """
A bool clock const ctmc C double dtmc E endinit endinvariant endmodule endobservables endplayer
endrewards endsystem false formula filter func F global G init invariant I int label max mdp min
module X nondeterministic observable observables of Pmin Pmax P pomdp prob probabilistic player pta R
rate rewards Rmin Rmax S stochastic system true U W smg
x y k z1 z2 pending wear crash goal done ready nofly wing_failed stop t h i a
uav ownship own intruder collision
""".split()
)
RESERVED_PREFIXES = ("hit_", "nofly_", "collide_")  # formula names the templates generate

# ---------------------------------------------------------------------------------------------
# Location-aware access to the TOML document


class Doc:
    """A parsed TOML document that can name the line of a field in its error messages."""

    def __init__(self, path: str, text: str):
        self.path = path
        self.text = text
        try:
            self.data = tomllib.loads(text)
        except ValueError as e:  # TOMLDecodeError, or a plain ValueError (an integer of > 4300 digits)
            m = re.search(r"\(at line (\d+), column (\d+)\)", str(e))
            msg = re.sub(r"\s*\(at line \d+, column \d+\)", "", str(e))
            raise ScenarioError(
                f"invalid TOML: {msg}",
                file=path,
                line=int(m.group(1)) if m else None,
                column=int(m.group(2)) if m else None,
            ) from None
        self._lines = text.splitlines()

    def line_of(self, dotted: str) -> int | None:
        """Line number of a dotted field such as ``grid.start`` (or of its nearest enclosing table)."""
        parts = dotted.split(".")
        for n in range(len(parts), 0, -1):
            line = self._find(parts[:n])
            if line is not None:
                return line
        return None

    def _find(self, path: list[str]) -> int | None:
        current: list[str] = []
        for i, line in enumerate(self._lines, 1):
            h = re.match(r"^\s*\[\s*([^\[\]]+?)\s*\]\s*(#.*)?$", line)
            if h:
                current = [s.strip().strip('"') for s in h.group(1).split(".")]
                if current == path:
                    return i
                continue
            kv = re.match(r"^\s*([A-Za-z0-9_\-.\"]+)\s*=", line)
            if not kv:
                continue
            full = current + [s.strip().strip('"') for s in kv.group(1).split(".")]
            if full == path:
                return i
            if (
                len(full) < len(path)
                and path[: len(full)] == full
                and re.search(r"[{,]\s*" + re.escape(path[len(full)]) + r"\s*=", line)
            ):
                return i  # a key inside an inline table
        return None

    def error(self, dotted: str, message: str, hint: str | None = None) -> ScenarioError:
        return ScenarioError(message, file=self.path, line=self.line_of(dotted), field=dotted, hint=hint)

    # typed getters -----------------------------------------------------------------------------

    def get(self, dotted: str, default: Any = ..., *, table: dict | None = None) -> Any:
        node: Any = self.data
        for part in dotted.split("."):
            if not isinstance(node, dict) or part not in node:
                if default is ...:
                    raise self.error(dotted, "is missing")
                return default
            node = node[part]
        return node

    def table(self, dotted: str, default: Any = ...) -> dict:
        v = self.get(dotted, default)
        if not isinstance(v, dict):
            raise self.error(dotted, f"must be a table, got {type(v).__name__}")
        return v

    def integer(self, dotted: str, default: Any = ..., *, lo: int | None = None, hi: int | None = None) -> int:
        v = self.get(dotted, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(dotted, f"must be an integer, got {v!r}")
        self._range(dotted, v, lo, hi)
        return v

    def number(
        self,
        dotted: str,
        default: Any = ...,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        hi_open: bool = False,
    ) -> float:
        return self.check_number(dotted, self.get(dotted, default), lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)

    def check_number(
        self,
        dotted: str,
        v: Any,
        *,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        hi_open: bool = False,
        what: str = "",
    ) -> float:
        """A value read from ``dotted`` (``what`` names its place inside it, e.g. "band 1: ")."""
        if isinstance(v, int) and not isinstance(v, bool) and abs(v) > 2**1023:  # beyond float range
            raise self.error(dotted, f"{what}must be a finite number, got an integer of {v.bit_length()} bits")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.error(dotted, f"{what}must be a finite number, got {v!r}")
        v = float(v)
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise self.error(dotted, f"{what}must be {'>' if lo_open else '>='} {lo}, got {v:g}")
        if hi is not None and (v > hi or (hi_open and v == hi)):
            raise self.error(dotted, f"{what}must be {'<' if hi_open else '<='} {hi}, got {v:g}")
        return v

    def string(
        self,
        dotted: str,
        default: Any = ...,
        *,
        pattern: re.Pattern | None = None,
        choices: tuple[str, ...] | None = None,
    ) -> str:
        v = self.get(dotted, default)
        if not isinstance(v, str):
            raise self.error(dotted, f"must be a string, got {v!r}")
        if pattern is not None and not pattern.match(v):
            raise self.error(
                dotted, f"{v!r} is not a valid name", hint="use letters, digits and '_', starting with a letter"
            )
        if choices is not None and v not in choices:
            raise self.error(dotted, f"must be one of {', '.join(choices)}, got {v!r}")
        return v

    def check_keys(self, dotted: str, allowed: set[str]) -> None:
        """Refuse keys a table does not know (a typo would otherwise fall back to a default)."""
        table = self.get(dotted, {})
        unknown = sorted(set(table) - allowed) if isinstance(table, dict) else []
        if unknown:
            raise self.error(
                f"{dotted}.{unknown[0]}",
                f"unknown key {unknown[0]!r} in [{dotted}]",
                hint=f"allowed: {', '.join(sorted(allowed))}",
            )

    def identifier(self, dotted: str, value: str) -> str:
        if not isinstance(value, str) or not IDENTIFIER.match(value):
            raise self.error(
                dotted,
                f"{value!r} is not a valid PRISM identifier",
                hint="use letters, digits and '_', starting with a letter",
            )
        if value in RESERVED or value.startswith(RESERVED_PREFIXES):
            raise self.error(
                dotted, f"{value!r} is reserved (a PRISM keyword or a name the template uses)", hint="pick another name"
            )
        return value

    def cell(self, dotted: str, value: Any, width: int, height: int) -> tuple[int, int]:
        if (
            not isinstance(value, list)
            or len(value) != 2
            or any(isinstance(c, bool) or not isinstance(c, int) for c in value)
        ):
            raise self.error(dotted, f"must be a cell [x, y] of two integers, got {value!r}")
        x, y = value
        if not (0 <= x < width and 0 <= y < height):
            raise self.error(
                dotted,
                f"cell {value} lies outside the {width} x {height} grid",
                hint=f"x must be in 0..{width - 1}, y in 0..{height - 1}",
            )
        return (x, y)

    def _range(self, dotted: str, v: float, lo: float | None, hi: float | None) -> None:
        if lo is not None and v < lo:
            raise self.error(dotted, f"must be >= {lo}, got {v}")
        if hi is not None and v > hi:
            raise self.error(dotted, f"must be <= {hi}, got {v}")
