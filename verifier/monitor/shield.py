"""The runtime shield (``--pilot``): a pilot proposes each manoeuvre, and the shield lets it through
only if the mission keeps its guarantee -- reaching the goal without a crash with probability >= p
-- whatever the pilot does afterwards. The rule (issue 27):

* L(s) is the certified lower bound of the best safety from s and Q_L(s, a) = sum P(s' | s, a)
  L(s') (twinguard.verifier.planning.shield_values: sound, with the rounding counted downwards, and
  through a manoeuvre's sub-step to the state it ends in); under ``--estimator robust`` both hold
  for every q of the step's credible box. L is recomputed at every step, at the step's estimates.
* The budget starts at b = p. An action a is allowed at s iff Q_L(s, a) >= b. The pilot's proposal
  is flown when allowed; otherwise the planner's decision when that is allowed, otherwise the
  safest action (the greatest Q_L); the record says who flew (``by``) and whether the proposal was
  ``blocked``.
* After the manoeuvre the budget is b * L(s') / Q_L(s, a) at the state s' it reached (L of the step
  that allowed it): its expectation is at least b and it never exceeds L(s').
* Where the carried budget exceeds every Q_L(s, a) -- the estimates moved and L fell -- the shield
  flies the safest action, raises a ``guarantee_fell`` alert saying by how much the guarantee from
  here fell (``shortfall``), and goes on with the budget that action keeps. Likewise when a
  stream's asset flew another action than the shield's (``deviation``).

Every step record carries ``shield``; README "Guarantees and limits" has the argument.
"""

from __future__ import annotations

import time
import weakref
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np

from twinguard.verifier.core import risk
from twinguard.verifier.core.errors import LogError, UsageError
from twinguard.verifier.core.options import ROBUST
from twinguard.verifier.planning import credible_box
from twinguard.verifier.planning.shield_values import Floor, FloorArrays, box_floor, point_floor

from .model import MissionModel
from .pilots import Choices, FilePilot, Pilot
from .plan import robust_planner
from .settings import MissionSettings

FLOORS_KEPT = 3  # the floors of the last steps (the next step carries its budget with the last one)
_ARRAYS: weakref.WeakKeyDictionary[MissionModel, FloorArrays] = weakref.WeakKeyDictionary()


def flown_action(rec: dict) -> Any:
    """The manoeuvre a step record flies next (an action's name; None when the step decided
    nothing): the shield's when a pilot flies, else the decision's."""
    if not rec.get("decision"):
        return None
    shield = rec.get("shield")
    return shield["flown"] if shield is not None else rec["decision"]["action"]


def carried(budget: float, q_lower: float, arrived_lower: float) -> float:
    """The budget after a manoeuvre allowed with ``budget <= q_lower``: budget * L(s') / Q_L, computed
    as (budget / Q_L) * L(s') -- the quotient is at most 1, so the result never exceeds L(s')."""
    if budget <= 0.0:
        return 0.0
    return (budget / q_lower) * arrived_lower


def floor_arrays(mm: MissionModel) -> FloorArrays:
    """The mission model's shield arrays, built at their first use and kept with the model."""
    arrays = _ARRAYS.get(mm)
    if arrays is None:
        arrays = _ARRAYS[mm] = FloorArrays(mm.engine.am, mm.intermediate)
    return arrays


class Shield:
    """The shield of one mission. :meth:`step` is the loop's hook at its decision point; what it
    writes depends only on the step's record and the shield records of the steps before it, so a
    resumed mission derives the same budgets (:meth:`replay`)."""

    def __init__(
        self,
        mm: MissionModel,
        settings: MissionSettings,
        pilot: Pilot,
        rng: Callable[[int], np.random.Generator],
        notes: list[str],
    ) -> None:
        if not mm.stopping:
            raise UsageError(
                "--pilot needs a model on which every scheduler ends in goal or crash almost surely "
                "(the shield's guarantee is a martingale stopped there)",
                hint="fly this model without --pilot",
            )
        self.mm, self.settings, self.pilot, self.rng, self.notes = mm, settings, pilot, rng, notes
        self.arrays = floor_arrays(mm)
        self.history: dict[int, tuple[dict, tuple | None, int]] = {}  # t -> (its shield record, floor key, state)
        self.logged: dict[int, str | None] = {}  # t -> the proposal a resumed log holds
        self._floors: OrderedDict[tuple, Floor] = OrderedDict()
        self._skipped = False

    # -- the floor of a step ----------------------------------------------------------------------
    def _key(self, rec: dict, s: int) -> tuple:
        if self.settings.estimator == ROBUST:
            return ("box", tuple(sorted((k, d["alpha"], d["beta"]) for k, d in rec["posteriors"].items())), s)
        return ("point", tuple(sorted(rec["estimates"].items())), s)

    def _floor(self, key: tuple) -> Floor:
        floor = self._floors.get(key)
        if floor is not None:
            self._floors.move_to_end(key)
            return floor
        mm, kind, values, s = self.mm, key[0], key[1], key[2]
        if kind == "box":
            posteriors = {k: risk.Beta(a, b) for k, a, b in values}
            credibility = float(self.settings.credibility or 0.0)  # set for the robust estimator
            box = credible_box({k: posteriors[k] for k in mm.parameters}, credibility, mm.built.ranges)
            floor = box_floor(self.arrays, mm.engine, robust_planner(mm), box, s)
        else:
            floor = point_floor(self.arrays, mm.engine, dict(values), s)
        self._floors[key] = floor
        while len(self._floors) > FLOORS_KEPT:
            self._floors.popitem(last=False)
        return floor

    # -- the hook ---------------------------------------------------------------------------------
    def step(self, rec: dict, s: int, timings: dict) -> None:
        """Add the shield's record to the step record ``rec`` (at state ``s``; its plan and decision
        made) and, where the guarantee fell, its alert (``rec["alert"]`` unless the plan raised one);
        its time goes to ``timings["shield"]``."""
        t0 = time.perf_counter()
        t = rec["t"]
        budget, arrival, alert = self._arrive(rec, s)
        out: dict = {"budget": budget, "carried_lower": arrival.pop("lower", None)}
        if rec.get("decision"):
            key = self._key(rec, s)
            floor = self._floor(key)
            out.update(self._decide(rec, s, floor, budget))
        else:
            key = None
            out.update(safety_lower=None, proposed=None, allowed=[], flown=None, q_lower=None, blocked=False, by=None)
            out["shortfall"] = 0.0
        if arrival:
            out["deviation"] = arrival
        alerts = [a for a in (alert, out.pop("_alert", None)) if a is not None]
        out["alert"] = (
            None if not alerts else {"kind": "guarantee_fell", "message": "; ".join(a["message"] for a in alerts)}
        )
        rec["shield"] = out
        if out["alert"] is not None and rec.get("decision") and rec.get("alert") is None:
            rec["alert"] = out["alert"]
        self.history[t] = (out, key, s)
        timings["shield"] = time.perf_counter() - t0

    def _arrive(self, rec: dict, s: int) -> tuple[float, dict, dict | None]:
        """The budget carried into step t from step t - 1 (p at t = 0), with the record of a
        deviation (a stream's asset flew another action than the shield's) and its alert."""
        t = rec["t"]
        if t == 0 or (t - 1) not in self.history:
            if t > 0:
                raise LogError(f"the shield has no record of step {t - 1}")
            return float(self.settings.threshold), {}, None
        prev, key, s_prev = self.history[t - 1]
        if key is None or prev["flown"] is None:
            raise LogError(f"step {t} follows step {t - 1}, which flew nothing")
        floor = self._floor(key)
        kept = min(prev["budget"], prev["q_lower"])  # the budget the flown action kept
        action = (rec.get("observation") or {}).get("action", prev["flown"])
        q = prev["q_lower"]
        arrival: dict = {"lower": floor.at(s)}
        alert = None
        if action != prev["flown"]:
            q = floor.q_of(self.mm.choices(s_prev)[action])
            arrival.update(action=action, q_lower=q, shortfall=max(0.0, kept - q))
            if q < kept:
                alert = {
                    "kind": "guarantee_fell",
                    "message": f"the asset flew {action}, not the shield's {prev['flown']}: its Q_L {q:.6f} is below "
                    f"the budget {kept:.6f}, so the mission's guarantee from here fell by {kept - q:.6f}",
                }
                kept = q
        return carried(kept, q, floor.at(s)), arrival, alert

    def _decide(self, rec: dict, s: int, floor: Floor, budget: float) -> dict:
        mm = self.mm
        choices = mm.choices(s)
        actions = list(choices)
        q = {a: floor.q_of(c) for a, c in choices.items()}
        allowed = [a for a in actions if q[a] >= budget]
        proposed = self._proposal(rec, s, actions, allowed, q)
        safest = max(actions, key=lambda a: q[a])
        planner = rec["decision"]["action"]
        out: dict = {"safety_lower": floor.at(s), "proposed": proposed, "allowed": allowed}
        shortfall, alert = 0.0, None
        if not allowed:
            flown, by, shortfall = safest, "safest", budget - q[safest]
            alert = {
                "kind": "guarantee_fell",
                "message": f"the shield's budget {budget:.6f} exceeds every action's Q_L at the current estimates "
                f"(best {q[safest]:.6f}, {safest}): the mission's guarantee from here falls by {shortfall:.6f}; "
                "flying the safest action",
            }
        elif proposed in allowed:
            flown, by = proposed, "pilot"
        elif planner in allowed:
            flown, by = planner, "planner"
        else:
            flown, by = safest, "safest"
        out.update(flown=flown, q_lower=q[flown], blocked=proposed is not None and proposed != flown, by=by)
        out["shortfall"] = shortfall
        out["_alert"] = alert
        return out

    def _proposal(self, rec: dict, s: int, actions: list[str], allowed: list[str], q: dict) -> str | None:
        t = rec["t"]
        mm = self.mm
        logged = t in self.logged
        if logged and not self.pilot.replayable:
            return self.logged[t]
        if not self._skipped and isinstance(self.pilot, FilePilot):
            self._skipped = True
            self.pilot.skip([(k, a) for k, a in sorted(self.logged.items()) if a is not None])
        costs = mm.engine.am.costs(rec["estimates"])
        choices = Choices(
            t=t,
            state=mm.valuation(s),
            actions=actions,
            allowed=allowed,
            q_lower=q,
            cost={a: float(costs[c]) for a, c in mm.choices(s).items()},
            rng=lambda: self.rng(t),
        )
        proposed = self.pilot.propose(choices)
        if logged and proposed != self.logged[t]:
            raise LogError(
                f"step {t}: the {self.pilot.name} pilot proposes {proposed} here, the log holds {self.logged[t]}"
            )
        if isinstance(self.pilot, FilePilot) and self.pilot.ended_at == t:
            self.notes.append(f"the pilot's stream {self.pilot.stream.name} ended at step {t}; the planner flew on")
        return proposed

    # -- resume -----------------------------------------------------------------------------------
    def replay(self, rec: dict, s: int, path: str) -> None:
        """Check a logged step's shield record by deriving it again from the record (its decision
        and proposal as logged) and the steps before it; a LogError naming the line if it differs."""
        logged = rec.get("shield")
        if not isinstance(logged, dict):
            raise LogError(f"line {rec['_line']}: the step has no shield record", file=path, line=rec["_line"])
        if rec.get("decision"):
            self.logged[rec["t"]] = logged.get("proposed")
        again = {k: v for k, v in rec.items() if k not in ("shield", "timings")}
        own = logged.get("alert")
        again["alert"] = None if rec.get("alert") == own else rec.get("alert")  # the plan's own alert
        self.step(again, s, {})
        if again["shield"] != logged or again["alert"] != rec.get("alert"):
            raise LogError(
                f"line {rec['_line']}: the shield's record does not follow from the step and the steps before it",
                file=path,
                line=rec["_line"],
            )

    def close(self) -> None:
        if isinstance(self.pilot, FilePilot):
            self.pilot.close()
