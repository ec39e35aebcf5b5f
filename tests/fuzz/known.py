"""Defects the fuzz tests know already: each has its regression case in test_regressions.py (a
strict xfail). A run whose problems all carry a known signature is counted as that defect, not
failed, so the sample keeps looking for new ones; when a defect is fixed, its xfail turns into a
failure and its entry here goes with the marker."""

from __future__ import annotations

import re

KNOWN = {
    # name: what the problem and the run's stderr show
    "integer beyond float range in a scenario": r"OverflowError: int too large to convert to float",
    "integer of more than 4300 digits": r"Exceeds the limit \(4300 digits\)|'ValueError' object has no attribute 'msg'",
    "multi-line property error": r"not one line at the end of stderr[\s\S]*error: invalid [\w ]*property",
    "refused resume cuts the log's last line": r"^a refused --resume changed the log",
    "resume after the last step: no policy_final.json": r"did not restore the policy maps",
    "Storm's unbounded result reported as bounds": r"\[bounds of width 0 that miss the reference\]",
    "Storm misbuilds a one-value range": r"\[the program assigns a variable with a one-value range\]",
}
NEVER_KNOWN = ("died by", "no answer within", "took ", "a Python traceback")


def known_defect(problem: str, stderr: str) -> str | None:
    """The name of the known defect ``problem`` (with the run's stderr) is, or None."""
    if problem.startswith(NEVER_KNOWN):
        return None
    text = problem + "\n" + stderr[-5000:]
    return next((name for name, sig in KNOWN.items() if re.search(sig, text)), None)
