"""Who proposes the next manoeuvre when a pilot flies (``--pilot``): a stream of proposals, a Python
function, or one of the built-in pilots of the tests and demos. The shield (:mod:`.shield`) decides
what is flown; a pilot only proposes.

* a file or ``-`` (stdin): one JSON object per line, ``{"t": 3, "action": "aggressive_east"}`` --
  the proposal for the decision of step t (``t`` optional; if given, it must be that step's), read
  as the mission reaches each decision and validated like an observation stream (a bad line is an
  error naming the file and the line, exit 2). When the stream ends the pilot proposes nothing
  more and the planner flies the rest of the mission (the end is noted);
* ``adversarial``: the action of least safety -- the least Q_L, allowed or not (the first of them in
  the state's order of actions);
* ``greedy-cost``: the cheapest action -- the least expected immediate cost at the current
  estimates (the model's cost reward of that choice: the manoeuvre's cost and the expected failure
  cost it is charged with), allowed or not;
* ``random``: an action drawn uniformly, allowed or not, from step t's own random stream
  (``SeedSequence([S, t, 3])``, S the ``--pilot-seed``, else the mission's ``--seed``);
* a function ``(t, state, allowed) -> action`` (the Python API): ``state`` the valuation, ``allowed``
  the actions the shield lets through; None proposes nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.options import PILOT_FUNCTION, PILOTS

from .stream import Stream, check_source, next_line

PilotFunction = Callable[[int, dict[str, int], list[str]], "str | None"]


@dataclass(frozen=True)
class Choices:
    """What a pilot sees at a decision: the step, the state, every action possible there (in the
    model's order), those the shield allows, each action's Q_L and expected immediate cost, and the
    step's random stream."""

    t: int
    state: Mapping[str, int]
    actions: Sequence[str]
    allowed: Sequence[str]
    q_lower: Mapping[str, float]
    cost: Mapping[str, float]
    rng: Callable[[], np.random.Generator]


class Pilot(Protocol):
    """Proposes an action (or None) at each decision; ``replayable``: its proposals can be asked
    again for the steps a resumed mission has logged (a stream's are checked against its lines)."""

    name: str
    replayable: bool

    def propose(self, choices: Choices) -> str | None: ...


class Adversarial:
    name, replayable = "adversarial", True

    def propose(self, choices: Choices) -> str | None:
        return min(choices.actions, key=lambda a: choices.q_lower[a])  # min keeps the first of ties


class GreedyCost:
    name, replayable = "greedy-cost", True

    def propose(self, choices: Choices) -> str | None:
        return min(choices.actions, key=lambda a: choices.cost[a])


class Random:
    name, replayable = "random", True

    def propose(self, choices: Choices) -> str | None:
        return str(choices.actions[int(choices.rng().integers(len(choices.actions)))])


class Function:
    """A Python function's proposals; a resumed mission takes the logged ones (it is not asked again)."""

    name, replayable = PILOT_FUNCTION, False

    def __init__(self, function: PilotFunction) -> None:
        if not callable(function):
            raise UsageError(f"a pilot must be a file, one of {', '.join(PILOTS)} or a function, got {function!r}")
        self.function = function

    def propose(self, choices: Choices) -> str | None:
        action = self.function(choices.t, dict(choices.state), list(choices.allowed))
        if action is None or (isinstance(action, str) and action in choices.actions):
            return action
        raise UsageError(
            f"the pilot function proposed {action!r} at step {choices.t}, which is no action of state "
            f"{dict(choices.state)}",
            hint=f"possible: {', '.join(choices.actions)}",
        )


class PilotStream(Stream):
    """Proposals, one JSON object per line: ``{"action": A}`` with an optional ``"t"``."""

    KEYS = {"t", "action"}
    WHAT = "the pilot's proposals"
    ITEM = "a proposal"

    def _check(self, obj) -> None:
        if not isinstance(obj, dict):
            raise self.error('a proposal is a JSON object {"t": ..., "action": ...}')
        unknown = sorted(set(obj) - self.KEYS)
        if unknown:
            raise self.error(f"unknown key(s) {', '.join(unknown)}", hint="keys: t, action")
        if "action" not in obj:
            raise self.error('missing "action"')
        if not isinstance(obj["action"], str):
            raise self.error('"action" must be a string')
        if "t" in obj and (isinstance(obj["t"], bool) or not isinstance(obj["t"], int)):
            raise self.error('"t" must be an integer')


class FilePilot:
    """The proposals of a JSON-lines file or stdin, read one line per decision."""

    replayable = False

    def __init__(self, source: str) -> None:
        self.name = source
        self.stream = PilotStream(source)
        self._feed: Iterator[tuple[int, dict]] = iter(self.stream)
        self.ended_at: int | None = None  # the step at which the stream ended

    def skip(self, logged: Sequence[tuple[int, str]]) -> None:
        """The lines a resumed mission has already used, checked against the logged proposals."""
        for t, action in logged:
            n, line = next_line(self._feed, self.stream)
            if line is None:
                raise self.stream.error(
                    f"the pilot's stream ends before the {len(logged)} proposals already in the log",
                    hint="resume with the pilot's stream the log was written from",
                )
            if line["action"] != action or line.get("t", t) != t:
                raise self.stream.error(
                    f"this proposal differs from the one logged for step {t} ({action})",
                    hint="resume with the pilot's stream the log was written from",
                )

    def propose(self, choices: Choices) -> str | None:
        if self.ended_at is not None:
            return None
        n, line = next_line(self._feed, self.stream)
        if line is None:
            self.ended_at = choices.t
            return None
        if "t" in line and line["t"] != choices.t:
            raise self.stream.error(
                f'"t": {line["t"]} but this proposal is for the decision of step {choices.t}',
                hint="one line per decision, in order; t is optional",
            )
        if line["action"] not in choices.actions:
            raise self.stream.error(
                f"action {line['action']!r} is not possible at {dict(choices.state)}",
                hint=f"possible: {', '.join(choices.actions)}",
            )
        return str(line["action"])

    def close(self) -> None:
        self.stream.close()


_BUILT_IN: dict[str, Callable[[], Pilot]] = {"adversarial": Adversarial, "greedy-cost": GreedyCost, "random": Random}


def check_pilot(name: str | None) -> None:
    """Refuse, before any work, a pilot's file that cannot be read (a built-in or a function needs
    no check; stdin neither)."""
    if name is not None and name != PILOT_FUNCTION and name not in _BUILT_IN:
        check_source(name, PilotStream.WHAT)


def pilot_for(name: str, function: PilotFunction | None = None) -> Pilot:
    """The pilot a mission's settings name: a built-in, a file (``-``: stdin) or the function given."""
    if name == PILOT_FUNCTION:
        if function is None:
            raise UsageError(
                "the mission's pilot is a Python function, and none was given",
                hint="pass the function again (pilot=...) to resume the mission",
            )
        return Function(function)
    if function is not None:
        raise UsageError(f"a pilot function was given, but the mission's pilot is {name!r}")
    if name in _BUILT_IN:
        return _BUILT_IN[name]()
    return FilePilot(name)
