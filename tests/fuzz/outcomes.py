"""Counting fuzz outcomes: inputs per surface, per exit code and per kind of message, and the
findings (inputs that broke a rule), for the table printed at the end of the session."""

from __future__ import annotations

import re
from collections import Counter, defaultdict

_LOCATION = re.compile(r"^(\S+?:\d+(:\d+)?: )+")  # file:line[:col]: (maybe repeated)
_QUOTED = re.compile(r"'[^']*('|$)|\"[^\"]*(\"|$)|`[^`]*(`|$)")
_NUMBER = re.compile(r"-?\b\d[\d,._eE+-]*\b")
_PATH = re.compile(r"(/[^\s:,;()]+)+")


def message_kind(message: str, words: int = 7) -> str:
    """The kind of an error message: without its location, paths, quoted text and numbers, cut to
    a few words ("invalid TOML: Expected ...", "field F: must be ...")."""
    text = message.removeprefix("error: ")[:300]
    text = _LOCATION.sub("", text)
    text = _PATH.sub("PATH", text).removeprefix("PATH: ")
    text = _QUOTED.sub("Q", text)
    text = _NUMBER.sub("N", text)
    text = text.split(" (", 1)[0]
    return " ".join(text.split()[:words]) or "(empty)"


class Tally:
    """Inputs counted per surface and outcome; findings kept with their reproducer."""

    def __init__(self):
        self.counts: dict[str, Counter] = defaultdict(Counter)  # surface -> Counter[(code, kind)]
        self.findings: dict[str, list[dict]] = defaultdict(list)  # surface -> [{problems, input, ...}]
        self.seconds: Counter = Counter()  # surface -> time in the commands
        self.notes: dict[str, Counter] = defaultdict(Counter)  # topic -> Counter[what]: side tallies

    def count(self, surface: str, code, kind: str, seconds: float = 0.0) -> None:
        self.counts[surface][(code, kind)] += 1
        self.seconds[surface] += seconds

    def note(self, topic: str, what: str) -> None:
        self.notes[topic][what] += 1

    def find(self, surface: str, problems: list[str], detail: dict) -> None:
        self.findings[surface].append({"problems": problems, **detail})

    def export(self) -> dict:
        """The tally as plain lists and dicts (what a pytest-xdist worker sends to the controller);
        of the findings only their problems (their reproducers are files already)."""
        return {
            "counts": [[s, code, kind, n] for s, c in self.counts.items() for (code, kind), n in c.items()],
            "findings": {s: [{"problems": f["problems"]} for f in found] for s, found in self.findings.items()},
            "seconds": dict(self.seconds),
            "notes": [[topic, what, n] for topic, c in self.notes.items() for what, n in c.items()],
        }

    def merge(self, data: dict) -> None:
        """Add a tally :meth:`export` made (another process's)."""
        for s, code, kind, n in data["counts"]:
            self.counts[s][(code, kind)] += n
        for s, found in data["findings"].items():
            self.findings[s].extend(found)
        self.seconds.update(data["seconds"])
        for topic, what, n in data["notes"]:
            self.notes[topic][what] += n

    def total(self, surface: str | None = None) -> int:
        surfaces = [surface] if surface else list(self.counts)
        return sum(sum(self.counts[s].values()) for s in surfaces)

    def lines(self, kinds_per_code: int = 8) -> list[str]:
        """The table: per surface its total, per exit code its count and most frequent kinds."""
        out = [f"fuzz inputs: {self.total()} in all"]
        for surface in sorted(self.counts):
            c = self.counts[surface]
            out.append(
                f"  {surface}: {sum(c.values())} inputs, {len(self.findings[surface])} findings "
                f"({self.seconds[surface]:.0f} s in the commands)"
            )
            by_code: dict = defaultdict(Counter)
            for (code, kind), n in c.items():
                by_code[code][kind] += n
            for code in sorted(by_code, key=str):
                kinds = by_code[code]
                out.append(f"    exit {code}: {sum(kinds.values())}")
                for kind, n in kinds.most_common(kinds_per_code):
                    out.append(f"      {n:6d}  {kind}")
                if len(kinds) > kinds_per_code:
                    rest = sum(kinds.values()) - sum(n for _, n in kinds.most_common(kinds_per_code))
                    out.append(f"      {rest:6d}  ({len(kinds) - kinds_per_code} other kinds)")
        for topic, c in sorted(self.notes.items()):
            out.append(f"  {topic}: {sum(c.values())}")
            for what, n in c.most_common(kinds_per_code):
                out.append(f"      {n:6d}  {what}")
            if len(c) > kinds_per_code:
                out.append(f"      {sum(c.values()) - sum(n for _, n in c.most_common(kinds_per_code)):6d}  (others)")
        for surface, found in sorted(self.findings.items()):
            for problem, n in Counter(p for f in found for p in f["problems"]).most_common():
                out.append(f"  FINDING {surface}: {n} x {problem}")
        return out


TALLY = Tally()  # one per process; tests/conftest.py gathers the workers' and prints it at the end
