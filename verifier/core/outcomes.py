"""The one exit-code rule for flown missions (``monitor``) and campaigns of them (``campaign``,
``sweep``). Shared codes (2 bad input, 4 certificate or Storm failure) live in :mod:`.errors`.

A mission's code, most serious first:

====  ==========================================================================================
1     the mission crashed
5     no crash, but at least one alert (at some step no scheduler met the safety threshold)
6     no crash, no alert, but unfinished: the observation stream paused or ``--steps`` cut it
0     the goal was reached without any alert
====  ==========================================================================================

A campaign's code is the most serious code of its missions, in the order 1 > 5 > 6 > 0.
"""

from __future__ import annotations

from collections.abc import Iterable

CRASH, ALERTED, UNFINISHED, CLEAN = 1, 5, 6, 0
_SEVERITY = (CRASH, ALERTED, UNFINISHED, CLEAN)

__all__ = ["CRASH", "ALERTED", "UNFINISHED", "CLEAN", "mission_exit_code", "campaign_exit_code"]


def mission_exit_code(outcome: str | None, alerts: int) -> int:
    """``outcome`` is the summary's ``"goal"``/``"crash"``/anything else (unfinished, paused: None);
    ``alerts`` the number of alerted steps."""
    if outcome == "crash":
        return CRASH
    if alerts:
        return ALERTED
    if outcome != "goal":
        return UNFINISHED
    return CLEAN


def campaign_exit_code(codes: Iterable[int]) -> int:
    """The most serious of the missions' codes (0 for no missions)."""
    seen = set(codes)
    return next((c for c in _SEVERITY if c in seen), CLEAN)
