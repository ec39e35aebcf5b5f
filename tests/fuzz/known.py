"""Defects the fuzz tests found and know already. Each has its minimal reproducer as a strict xfail
in tests/fuzz/test_regressions.py (named here; test_regressions checks that the two lists agree),
and a signature: a run whose problems all match known signatures is counted as that defect, not
failed, so the sample and the campaigns keep looking for new ones. When a defect is fixed its xfail
turns into a failure: remove the marker there and the entry here."""

from __future__ import annotations

import re
from dataclasses import dataclass


@dataclass(frozen=True)
class Known:
    signature: str  # a regular expression over the problem and the run's stderr
    regressions: tuple  # the test functions of test_regressions.py that reproduce it


KNOWN: dict[str, Known] = {}
NEVER_KNOWN = ("died by", "no answer within", "took ", "a Python traceback")


def known_defect(problem: str, stderr: str) -> str | None:
    """The name of the known defect ``problem`` (with the run's stderr) is, or None."""
    if problem.startswith(NEVER_KNOWN):
        return None
    text = problem + "\n" + stderr[-5000:]
    return next((name for name, k in KNOWN.items() if re.search(k.signature, text)), None)
