"""Schedulers as a test gives them, brought to one form: a function from a state's valuation (a
tuple in the model's variable order) to a distribution over action names, exact.

A scheduler is one of

* a ``twinguard.scheduler/1`` file (a path; what ``twinguard verify`` writes), or the
  :class:`~twinguard.verifier.planning.stored.StoredScheduler` read from one;
* a mapping from a valuation tuple (in :attr:`ReferenceModel.variables
  <twinguard.verifier.testing.models.ReferenceModel.variables>` order) to an action name or to a
  distribution ``{action: probability}``;
* a function from a valuation ``{variable: value}`` to the same, or None where it has no answer.

A distribution's probabilities must be in [0, 1] and sum to one (within the scheduler file's
tolerance); they are then normalised to sum to exactly one."""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from fractions import Fraction

from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.planning.stored import SUM_TOLERANCE, StoredScheduler, read_scheduler

from .models import ReferenceModel

Action = str | Mapping[str, float]
Key = tuple[int, ...]


@dataclass(frozen=True)
class Policy:
    """A scheduler in one form: ``decide(key)`` is its distribution at a state (None: not covered)."""

    name: str
    decide: Callable[[Key], dict[str, Fraction] | None]
    start: Key | None = None  # the state the scheduler was computed from (a file's initial_state)


SchedulerLike = (
    str | os.PathLike[str] | StoredScheduler | Mapping[Key, Action] | Callable[[dict[str, int]], Action | None] | Policy
)
"""Any of the module docstring's forms (or a :class:`Policy` already made)."""


def distribution(action: Action, where: str) -> dict[str, Fraction]:
    """An action name or ``{action: probability}`` as an exact distribution (module docstring)."""
    if isinstance(action, str):
        return {action: Fraction(1)}
    if not isinstance(action, Mapping) or not action:
        raise UsageError(f"{where}: {action!r} is neither an action name nor {{action: probability}}")
    out: dict[str, Fraction] = {}
    for name, p in action.items():
        if not isinstance(name, str):
            raise UsageError(f"{where}: the action {name!r} is not a name")
        if isinstance(p, bool) or not isinstance(p, (int, float, Fraction)) or not (math.isfinite(p) and 0 <= p <= 1):
            raise UsageError(f"{where}: action {name}: {p!r} is not a probability")
        if p > 0:
            out[name] = Fraction(p)
    total = sum(out.values(), Fraction(0))
    if abs(float(total) - 1.0) > SUM_TOLERANCE:
        raise UsageError(f"{where}: the probabilities sum to {float(total)!r}, not 1")
    return {name: p / total for name, p in out.items()}


def as_policy(scheduler: SchedulerLike, model: ReferenceModel) -> Policy:
    """The scheduler in the form of :class:`Policy` (module docstring)."""
    if isinstance(scheduler, Policy):
        return scheduler
    if isinstance(scheduler, (str, os.PathLike)):
        scheduler = read_scheduler(os.fspath(scheduler))
    if isinstance(scheduler, StoredScheduler):
        return _stored(scheduler, model)
    if isinstance(scheduler, Mapping):
        table = dict(scheduler)
        name = "the scheduler mapping"

        def decide_key(key: Key) -> dict[str, Fraction] | None:
            found = table.get(key)
            return None if found is None else distribution(found, f"{name} at {model.show(key)}")

        return Policy(name, decide_key)
    if callable(scheduler):
        fn = scheduler
        name = f"the scheduler {getattr(fn, '__name__', repr(fn))}"

        def decide_call(key: Key) -> dict[str, Fraction] | None:
            found = fn(dict(zip(model.variables, key)))
            return None if found is None else distribution(found, f"{name} at {model.show(key)}")

        return Policy(name, decide_call)
    raise UsageError(
        f"{scheduler!r} is not a scheduler",
        hint="give a scheduler*.json file, a mapping valuation -> action, or a function of the valuation",
    )


def _stored(stored: StoredScheduler, model: ReferenceModel) -> Policy:
    if sorted(stored.variables) != sorted(model.variables):
        raise UsageError(
            f"{stored.path}: variables: {', '.join(stored.variables)} do not match {model.name}'s "
            f"{', '.join(model.variables)}",
            hint="give the model the scheduler was computed for",
        )
    order = [stored.variables.index(v) for v in model.variables]  # model position -> file position
    table = {tuple(k[i] for i in order): d for k, d in stored.table.items()}
    start = None if stored.initial is None else tuple(stored.initial[i] for i in order)

    def decide(key: Key) -> dict[str, Fraction] | None:
        found = table.get(key)
        return None if found is None else distribution(found, f"{stored.path} at {model.show(key)}")

    return Policy(stored.path, decide, start)


def as_stored(policy: Policy, model: ReferenceModel) -> StoredScheduler:
    """The policy as the scheduler table ``twinguard evaluate`` reads: every state with a decision
    that it covers, and every state with a single choice (which takes it; the policy is not asked)."""
    decisions = model.decisions()
    table: dict[Key, dict[str, float]] = {}
    for key, names in model.choices().items():
        if key not in decisions:
            if len(names) == 1:
                table[key] = {names[0]: 1.0}
            continue
        dist = policy.decide(key)
        if dist is not None:
            table[key] = {a: float(p) for a, p in dist.items()}
    randomised = any(len(d) > 1 for d in table.values())
    return StoredScheduler(
        path=policy.name,
        kind="memoryless randomised" if randomised else "memoryless deterministic",
        objective=None,
        variables=model.variables,
        table=table,
        initial=policy.start,
    )
