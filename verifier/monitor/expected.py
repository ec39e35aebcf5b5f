"""How long a mission is expected to be: the length of every progress report of missions (the
monitor's bar, a campaign's steps over all its missions).

A UAV mission's length is the steps flown plus the fewest steps left through the remaining targets
(:func:`twinguard.generator.uav.remaining_mission`; from the start, the scenario's shortest
mission), at most the step cap; it grows with a detour and is the steps flown once the mission is
over. Other models are expected to use their step cap.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from twinguard.generator.uav import remaining_mission


def expected_steps(spec: Mapping[str, Any], record: Mapping[str, Any] | None, cap: int) -> int:
    """The expected length of a mission of the rendered scenario ``spec`` at the step ``record`` of
    its log (None: before the first step), at most ``cap``."""
    if record is not None and record.get("kind") == "step" and record.get("status") not in (None, "flying"):
        return int(record["t"])  # over: what was flown
    context = spec.get("context") or {}
    state = (record or {}).get("state") or {}
    if record is None:
        left, t = spec.get("shortest_mission"), 0
    elif {"width", "targets"} <= set(context) and {"x", "y", "k"} <= set(state):
        left, t = remaining_mission(context, (state["x"], state["y"]), state["k"]), int(record["t"])
    else:
        return cap
    return cap if not isinstance(left, int) else min(cap, t + left)


def spec_of(source: object) -> Mapping[str, Any]:
    """The rendered spec that sizes a mission's progress: a scenario's; none for a PRISM model's
    twin (its missions are expected to use their step cap)."""
    spec = getattr(source, "spec", None)
    return spec if isinstance(spec, Mapping) else {}
