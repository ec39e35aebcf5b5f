"""Model checking with sound bounds: values at the initial state, memoryless schedulers, induced
chains, and the user's own properties (``--property``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import stormpy

from verifier.core.bounds import Bounds
from verifier.core.errors import ModelError, UsageError

from ._log import call


def sound_environment(precision: float = 1e-6):
    """Storm's sound environment (value iteration with lower and upper bounds) at a relative
    precision, for the MDP (min-max) and the DTMC (native) solvers."""
    env = stormpy.environments.sound()
    r = stormpy.Rational(repr(float(precision)))
    env.solver().min_max().precision = r
    env.solver().native().precision = r
    return env


def value(model, prop, env, *, what: str) -> Bounds:
    """A quantitative property at the model's (only) initial state, with Storm's sound bounds."""
    r = call(stormpy.model_checking, model, prop, environment=env, what=what)
    return Bounds.of(r[model.initial_states[0]])


def scheduler(model, prop, env, *, what: str):
    """The memoryless deterministic scheduler Storm computes for ``prop`` (an opaque handle)."""
    r = call(stormpy.model_checking, model, prop, environment=env, extract_scheduler=True, what=what)
    if not r.has_scheduler:
        raise ModelError(f"Storm returned no scheduler while {what}")
    return r.get_scheduler()


def induced(model, sched, *, what: str):
    """The DTMC a scheduler induces on the part of the model it reaches (labels, rewards, state
    valuations and choice labels kept)."""
    return call(model.apply_scheduler, sched, what=what)


def scheduler_choices(sched, n_states: int) -> np.ndarray:
    """int64[states]: the scheduler's choice at every state, as an index among the state's choices."""
    return np.fromiter((sched.get_choice(s).get_deterministic_choice() for s in range(n_states)),
                       dtype=np.int64, count=n_states)


def scheduler_choice(sched, state: int) -> int:
    """The scheduler's choice at one state, as an index among the state's choices."""
    return int(sched.get_choice(int(state)).get_deterministic_choice())


_COMPARISONS = {"GEQ": ">=", "GREATER": ">", "LEQ": "<=", "LESS": "<"}


@dataclass
class UserProperty:
    """A property from --property: the quantitative formula to check and, if it had one, its bound."""

    text: str
    formula: object
    comparison: str | None
    bound: float | None

    @property
    def checked(self) -> str:
        return str(self.formula)


def prepare_property(text: str, prop) -> UserProperty:
    """``P>=0.9 [..]`` becomes ``Pmin=? [..]`` with bound (>=, 0.9): on an MDP a bound without
    min/max must hold for every scheduler. Qualitative and multi-objective formulas are refused."""
    f = prop.get_raw_formula()
    if not (f.is_probability_operator_formula or f.is_reward_operator_formula):
        raise UsageError(f"--property {text!r} is not a P or R operator",
                         hint="write e.g. 'Pmax=? [F \"goal\"]' or 'P>=0.9 [F \"goal\"]'")
    q = f.clone()
    comparison = bound = None
    if f.has_bound:
        comparison = _COMPARISONS[str(f.comparison_type).split(".")[-1]]
        bound = float(f.threshold_expr.evaluate_as_double())
        q.remove_bound()
        if not f.has_optimality_type:
            OD = stormpy.logic.OptimizationDirection
            q.set_optimality_type(OD.MINIMIZE if comparison in (">=", ">") else OD.MAXIMIZE)
    return UserProperty(text=text, formula=q, comparison=comparison, bound=bound)


def check_user_property(model, up: UserProperty, env) -> Bounds:
    r = call(stormpy.model_checking, model, up.formula, environment=env, what=f"checking {up.text}")
    if not r.is_quantitative():
        raise UsageError(f"--property {up.text!r} has no numerical value")
    return Bounds.of(r[model.initial_states[0]])
