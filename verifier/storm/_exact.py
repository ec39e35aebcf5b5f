"""Exact arithmetic (``verify --exact``): the MDP built with rational probabilities and checked by
Storm's exact engine, and a deterministic scheduler's induced chain checked the same way.

The parameters' values are substituted as the exact rationals of their doubles (``0.1`` is
3602879701896397/36028797018963968, the double the float build uses), every other number of the
program as written (a literal ``0.1`` is 1/10). Storm's exact environment solves the MDP and the
chains in rational arithmetic (lower = upper); a value comes back as a :class:`~fractions.Fraction`,
or as ``math.inf`` where Storm's graph analysis finds an expected reward infinite."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import stormpy

from twinguard.verifier.core.errors import ModelError

from ._building import builder_options
from ._calls import call
from ._check import initial_state
from ._handles import Formula, Model, Program, Property
from ._program import define_constants
from ._rewards import with_zero_rewards

ExactValue = Fraction | float  # a Fraction, or math.inf (an infinite expected reward)


def fraction_text(x: Fraction) -> str:
    """``270/49`` (``3`` for an integer): how an exact value is written in reports and to Storm."""
    return str(x.numerator) if x.denominator == 1 else f"{x.numerator}/{x.denominator}"


def exact_text(x: ExactValue) -> str:
    """:func:`fraction_text`, or ``"inf"``."""
    return "inf" if isinstance(x, float) and math.isinf(x) else fraction_text(Fraction(x))


def build_exact(program: Program, values: dict[str, float], path: str, properties: list[Property]) -> Model:
    """The MDP of ``program`` (its parameters still open) at ``values``, built in rational
    arithmetic with Storm's exploration checks (variable ranges, deadlocks, and rows that must sum
    to exactly one). ``properties``: the ones the float build was given (the same builder options,
    so the same states in the same order)."""
    exact = {name: fraction_text(Fraction(float(v))) for name, v in values.items()}
    prog, parsed = define_constants(program, exact, path, list(properties))
    options = builder_options(parsed)
    options.set_exploration_checks()
    model = call(
        stormpy.build_model[stormpy.Rational],
        prog,
        options=options,
        what=f"building {path} in exact arithmetic",
        error=ModelError,
        file=path,
    )
    return with_zero_rewards(model, stormpy.Rational)


def _exact(x: object) -> ExactValue:
    v = getattr(x, "value", x)
    if isinstance(v, float):  # Storm's exact engine writes an infinite reward as a double infinity
        if math.isinf(v) and v > 0:
            return math.inf
        raise ModelError(f"Storm's exact engine returned the double {v!r} where a rational was expected")
    return Fraction(str(v))


def exact_value(model: Model, prop: Property | Formula, *, what: str) -> ExactValue:
    """A quantitative property at the model's (only) initial state, by Storm's exact engine."""
    init = initial_state(model, what=what)
    env = stormpy.environments.exact()
    r = call(stormpy.model_checking, model, prop, environment=env, what=what)
    return _exact(r[init])


def exact_chain(model: Model, choices: np.ndarray, prop: Property | Formula, *, what: str) -> Model:
    """The chain that the deterministic memoryless scheduler ``choices`` (int[states]: a choice
    index among each state's choices, as :func:`~._check.scheduler_choices` gives) induces on the
    exact MDP ``model``. (Python cannot make a Storm scheduler: one of Storm's exact schedulers,
    for ``prop``, has every choice replaced.)"""
    if len(choices) != model.nr_states:
        raise ValueError(f"{len(choices)} choices for a model of {model.nr_states} states")
    r = call(
        stormpy.model_checking,
        model,
        prop,
        environment=stormpy.environments.exact(),
        extract_scheduler=True,
        what=what,
    )
    sched = r.get_scheduler()
    chooser = stormpy.models.SchedulerChoice[stormpy.Rational]
    for s, c in enumerate(np.asarray(choices, dtype=np.int64).tolist()):
        sched.set_choice(chooser(int(c)), s)
    return call(model.apply_scheduler, sched, what=what)


def same_states(exact: Model, other: Model) -> bool:
    """Do the exact and the float build have the same states, choices and transitions, each state
    with the same variable values (so one's state and choice indices are the other's)?"""
    if (exact.nr_states, exact.nr_choices, exact.nr_transitions) != (
        other.nr_states,
        other.nr_choices,
        other.nr_transitions,
    ):
        return False
    if list(exact.nondeterministic_choice_indices) != list(other.nondeterministic_choice_indices):
        return False
    if exact.has_state_valuations() and other.has_state_valuations():
        a, b = exact.state_valuations, other.state_valuations
        return all(str(a.to_json(s)) == str(b.to_json(s)) for s in range(exact.nr_states))
    return True
