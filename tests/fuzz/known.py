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
    signature: str          # a regular expression over the problem and the run's stderr
    regressions: tuple      # the test functions of test_regressions.py that reproduce it


KNOWN = {
    "multi-line property error": Known(
        r"not one line at the end of stderr[\s\S]*error: invalid [\w ]*property",
        ("test_an_invalid_property_is_a_one_line_error",)),
    "a field name with a newline in a message": Known(
        r"not one line at the end of stderr[\s\S]*field '[^'\n]*\n",
        ("test_a_key_with_a_newline_is_a_one_line_error",)),
    "resume after the last step: no policy_final.json": Known(
        r"did not restore the policy maps",
        ("test_resume_after_the_last_step_restores_the_final_policy_map",)),
    "memory limit counts pages shared with the parent": Known(
        r"(?!)",            # a refusal of valid input (exit 2) breaks no rule: counted, never matched
        ("test_the_memory_limit_does_not_count_pages_shared_with_the_parent",)),
    "an empty reward structure is a Storm failure": Known(
        r"Reward model for formula is empty",
        ("test_an_empty_reward_structure_is_not_a_storm_failure",)),
    "an initial state both goal and crash is a Storm failure": Known(
        r"illegal column 18446744073709551615",
        ("test_an_initial_state_that_is_goal_and_crash_is_not_a_storm_failure",)),
    "Storm misbuilds a one-value range": Known(
        r"\[the program assigns a variable with a one-value range\]",
        ("test_a_variable_with_a_one_value_range_does_not_change_the_answer",)),
}
NEVER_KNOWN = ("died by", "no answer within", "took ", "a Python traceback")


def known_defect(problem: str, stderr: str) -> str | None:
    """The name of the known defect ``problem`` (with the run's stderr) is, or None."""
    if problem.startswith(NEVER_KNOWN):
        return None
    text = problem + "\n" + stderr[-5000:]
    return next((name for name, k in KNOWN.items() if re.search(k.signature, text)), None)
