"""Model checking with sound bounds: values at the initial state, memoryless schedulers, induced
chains, and the user's own properties (``--property``)."""

from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass
from fractions import Fraction
from typing import Any, overload

import numpy as np
import stormpy

from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.errors import ModelError, UsageError
from twinguard.verifier.core.jsonread import loads
from twinguard.verifier.core.options import DEFAULT_METHOD, check_method
from twinguard.verifier.core.tolerances import ROUNDING

from ._calls import call
from ._handles import Environment, Formula, Hint, Model, Program, Property, Scheduler
from ._nested import check_nested, is_nested

_MIN_MAX = stormpy.environments.sound().solver().min_max().method.__class__
_NATIVE = stormpy.environments.sound().solver().native().method.__class__
# verify --method (twinguard.verifier.core.options.METHODS) -> Storm's min-max (MDP) and native
# (chain) methods; None keeps the sound environment's own (topological / optimistic value iteration)
_METHODS = {
    "topological": None,
    "interval-iteration": "INTERVAL_ITERATION",
    "optimistic-value-iteration": "OPTIMISTIC_VALUE_ITERATION",
}


def sound_environment(precision: float = 1e-6, method: str = DEFAULT_METHOD) -> Environment:
    """Storm's sound environment (value iteration with lower and upper bounds) at a relative
    precision, for the MDP (min-max) and the DTMC (native) solvers, with one of Storm's sound
    solution methods (:data:`~twinguard.verifier.core.options.METHODS`; others are refused)."""
    env = with_precision(stormpy.environments.sound(), precision)
    name = _METHODS[check_method(method)]
    if name is not None:
        env.solver().min_max().method = getattr(_MIN_MAX, name)
        env.solver().native().method = getattr(_NATIVE, name)
    return env


def with_precision(env: Environment, precision: float) -> Environment:
    """``env`` with its min-max (MDP) and native (DTMC) solvers at this relative precision."""
    r = stormpy.Rational(repr(float(precision)))
    env.solver().min_max().precision = r
    env.solver().native().precision = r
    return env


def rounding(model: Model) -> float:
    """An estimate of the floating-point error of a value computed on ``model``, relative to its
    magnitude: (mean row length + 1) x states x machine epsilon, twice over. A value iteration sums a
    row's products per state (about row length + 1 roundings) and, on an acyclic model, propagates
    them along paths of at most ``states`` steps; the factor 2 covers the final difference of bounds."""
    per_row = model.nr_transitions / max(1, model.nr_choices) + 1.0
    return 2.0 * per_row * model.nr_states * sys.float_info.epsilon


def widened(b: Bounds, relative: float) -> Bounds:
    """``b`` with each bound moved outwards by ``relative`` x |bound| and one more ulp: a bound computed
    in floating point, exactly on p, must not decide "holds" inside rounding noise. (The values are
    sums of non-negative products, so their rounding error is relative to their magnitude.) A lower
    bound of exactly 0 stays 0, and an infinite bound stays infinite (inf - relative x inf would be
    nan: an expected reward of infinity, decided by Storm's graph analysis, is no rounded number)."""
    lo = (
        b.lower
        if b.lower == 0.0 or math.isinf(b.lower)
        else math.nextafter(b.lower - relative * abs(b.lower), -math.inf)
    )
    hi = b.upper if math.isinf(b.upper) else math.nextafter(b.upper + relative * abs(b.upper), math.inf)
    return Bounds(b.value, lo, hi)


# why Storm's sound engine may leave a value without bounds, by the kind of property
_UNBOUNDED_REWARD = (
    "this happens e.g. for a minimal expected reward with a zero-reward loop (an end component); "
    "make every loop cost, or leave the property out"
)
_UNBOUNDED_PATH = (
    "Storm checks a path formula that nests temporal operators (X X, F G, X F ...) as LTL, through an "
    "automaton, without sound bounds; write one temporal operator per P (nested P operators are settled "
    "soundly), or leave the property out"
)


def _sound(x: Any, what: str, model: Model | None = None, *, hint: str = _UNBOUNDED_REWARD) -> Bounds:
    """Storm's value with its sound bounds. Storm's sound engine returns a value without bounds
    where it cannot bound it (e.g. a minimal reward with a zero-reward end component); a value
    without bounds is never decided as if it were exact. One exception: on a Markov chain (no
    choices, so no end component can mislead a value iteration) a value of 0 or infinity without
    bounds is what Storm's graph analysis decided before any numeric solver ran (a state that
    collects no reward before the target, or misses it with positive probability), and is exact."""
    if getattr(x, "has_lower", True) is False or getattr(x, "has_upper", True) is False:
        v = float(x.value)
        if model is not None and _is_chain(model) and (v == 0.0 or v == math.inf):
            return Bounds(v, v, v)
        raise ModelError(
            f"Storm's sound engine gave {what} a value ({float(x.value):.10g}) without sound bounds, "
            "so twinguard cannot decide it",
            hint=hint,
        )
    return Bounds.of(x)


def _is_chain(model: Model) -> bool:
    """Whether ``model`` is a Markov chain (a DTMC: one choice per state)."""
    return model.model_type == stormpy.models.ModelType.DTMC


def initial_states(model: Model) -> list[int]:
    """The model's initial states, in Storm's order."""
    return [int(s) for s in model.initial_states]


def initial_state(model: Model, *, what: str) -> int:
    """The model's only initial state. A value "at the initial state" is one number only when there
    is one: a model with several (``init ... endinit``) is refused here, naming them, for every
    analysis that computes at one state (the safety analysis, schedulers, the monitor, evaluate)."""
    states = initial_states(model)
    if len(states) == 1:
        return states[0]
    shown = ", ".join(f"({describe_state(model, s)})" for s in states[:4]) + (", ..." if len(states) > 4 else "")
    raise ModelError(
        f"{what} needs exactly one initial state; the model has {len(states)} initial states: {shown}",
        hint="pick one with --from-state",
    )


def describe_state(model: Model, state: int) -> str:
    """A state by its variable values (``s=1, t=0``) where the model has them, else by its index."""
    if not model.has_state_valuations():
        return f"state {int(state)}"
    values = loads(str(model.state_valuations.to_json(int(state))))
    return ", ".join(f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in values.items())


def value(model: Model, prop: Property | Formula, env: Environment, *, what: str) -> Bounds:
    """A quantitative property at the model's (only) initial state: Storm's sound bounds, widened
    by the estimated floating-point error of the computation (:func:`rounding`). An expected reward
    on a Markov chain that Storm leaves without bounds gets twinguard's own (:func:`_chain_reward`)."""
    init = initial_state(model, what=what)
    r = call(stormpy.model_checking, model, prop, environment=env, what=what)
    try:
        b = _sound(r[init], what, model)
    except ModelError:
        certified = _chain_reward(model, prop, float(getattr(r[init], "value", math.nan)), what)
        if certified is None:
            raise
        b = certified
    return widened(b, rounding(model))


def _chain_reward(model: Model, prop: Property, storm_value: float, what: str) -> Bounds | None:
    """Sound bounds of ``R{..}=? [F target]`` on a Markov chain from an inductive certificate
    (:mod:`twinguard.verifier.core.inductive`), for the values Storm's sound engine returns without an upper
    bound (seen on chains whose zero-cost cycles lie among states of value 0: Storm solved the one
    remaining state, exactly, and reported [0, -]). None when the property is of another kind, or no
    certificate passes; a Storm value outside the certified bounds is an error."""
    from twinguard.verifier.core.inductive import expected_reward_bounds

    from ._arrays import export_arrays

    f = prop.get_raw_formula()
    if not (_is_chain(model) and f.is_reward_operator_formula and f.subformula.is_eventually_formula):
        return None
    target_formula = f.subformula.subformula
    target = call(stormpy.model_checking, model, target_formula, what=f"{what}: its target states")
    target_states = np.zeros(model.nr_states, dtype=bool)
    target_states[list(target.get_truth_values_vector())] = True  # a BitVector iterates its set bits
    names = list(model.reward_models)
    name = f.reward_name if f.has_reward_model_name() else (names[0] if len(names) == 1 else None)
    if name is None:
        return None
    arrays = export_arrays(model, rewards=(name,))
    init = initial_state(model, what=what)
    got = expected_reward_bounds(arrays.matrix.tocsr(), arrays.rewards[name], target_states, init)
    if got is None:
        return None
    v, lo, hi = got
    if not (lo - ROUNDING * abs(lo) <= storm_value <= hi + ROUNDING * abs(hi)):
        raise ModelError(
            f"Storm's value {storm_value:.12g} for {what} lies outside twinguard's certified "
            f"bounds [{lo:.12g}, {hi:.12g}]"
        )
    return Bounds(storm_value if lo <= storm_value <= hi else v, lo, hi)


def only_these_states(maybe: np.ndarray, fixed: np.ndarray | None = None) -> Hint:
    """Storm's hint to solve only the ``maybe`` states (a boolean array over the model's states):
    a part of the model whose successors lie in it or among the states the property settles (its
    targets), free of end components (in a model where every scheduler ends). Storm takes every
    other state's value from ``fixed`` (default 0; a probability must be 0 or 1 there: 1 at the
    target states of an until, 0 elsewhere; a reward 0 or infinity), so the values outside the part
    are meaningless, and a maybe state's value is the one a whole solve gives it."""
    n = int(maybe.size)
    hint = stormpy.ExplicitModelCheckerHint[float]()
    hint.set_maybe_states(stormpy.datastructures.BitVector(n, np.flatnonzero(maybe).tolist()))
    hint.set_result_hint(np.zeros(n).tolist() if fixed is None else np.asarray(fixed, dtype=float).tolist())
    hint.set_compute_only_maybe_states(True)
    hint.set_no_end_components_in_maybe_states(True)
    return hint


@overload
def value_vectors(
    model: Model, prop: Property | Formula, env: Environment, *, what: str, at: int, hint: Hint | None = None
) -> tuple[np.ndarray, Bounds]: ...
@overload
def value_vectors(
    model: Model, prop: Property | Formula, env: Environment, *, what: str, at: None = None, hint: Hint | None = None
) -> tuple[np.ndarray, None]: ...
def value_vectors(
    model: Model,
    prop: Property | Formula,
    env: Environment,
    *,
    what: str,
    at: int | None = None,
    hint: Hint | None = None,
) -> tuple[np.ndarray, Bounds | None]:
    """A quantitative property at every state: (the values as a float64 array, and the sound bounds
    at state ``at`` widened by :func:`rounding`, or None). ``hint``: :func:`only_these_states` (the
    values outside its maybe states are then meaningless)."""
    r = call(stormpy.model_checking, model, prop, environment=env, only_initial_states=False, hint=hint, what=what)
    values = np.fromiter(r.get_value_vector(), dtype=np.float64, count=model.nr_states)
    if at is None:
        return values, None
    b = Bounds(float(values[at]), float(r.get_lower_bound(at)), float(r.get_upper_bound(at)))
    return values, widened(Bounds.of(b), rounding(model))


def holds(model: Model, prop: Property | Formula, *, what: str) -> bool:
    """A qualitative property (``P>=1 [..]`` and the like, decided by Storm's graph analysis) at the
    model's initial state."""
    init = initial_state(model, what=what)
    r = call(stormpy.model_checking, model, prop, what=what)
    if not r.is_qualitative():
        raise ModelError(f"{prop} is not a qualitative property")
    return bool(r[init])


def scheduler(model: Model, prop: Property | Formula, env: Environment, *, what: str) -> Scheduler:
    """The memoryless deterministic scheduler Storm computes for ``prop`` (an opaque handle), with
    a choice at every state (:func:`completed`)."""
    r = call(stormpy.model_checking, model, prop, environment=env, extract_scheduler=True, what=what)
    if not r.has_scheduler:
        raise ModelError(f"Storm returned no scheduler while {what}")
    return completed(r.get_scheduler(), model.nr_states)


def completed(sched: Scheduler, n_states: int) -> Scheduler:
    """``sched`` with the first choice (local index 0, which every state has: Storm gives a deadlock
    a self-loop) at every state where Storm left the choice undefined; edited in place, returned.

    Storm leaves a choice undefined where its graph analysis settled the state's value whatever the
    state does: a state where the until formula is already decided (``!"goal" U ..`` at a goal
    state, ``!"crash" U "goal"`` at a crash state that is not goal). Such a choice changes no value
    of the property the scheduler was computed for, at that state or any other; but Storm cannot
    apply a partial scheduler ("Cannot insert value at illegal column 18446744073709551615") nor
    read a choice from it, so every choice twinguard exports or applies is made explicit here."""
    if not sched.partial:
        return sched
    chooser = stormpy.models.SchedulerChoice[float]
    for memory in range(sched.memory_size):
        for s in range(n_states):
            if not sched.get_choice(s, memory).defined:
                sched.set_choice(chooser(0), s, memory)
    return sched


def induced(model: Model, sched: Scheduler, *, what: str) -> Model:
    """The DTMC a scheduler induces on the part of the model it reaches (labels, rewards, state
    valuations and choice labels kept); undefined choices are completed first (:func:`completed`)."""
    return call(model.apply_scheduler, completed(sched, model.nr_states), what=what)


def scheduler_choices(sched: Scheduler, n_states: int) -> np.ndarray:
    """int64[states]: the scheduler's choice at every state, as an index among the state's choices
    (0 where Storm left it undefined, as :func:`completed` makes it)."""
    if sched.partial:
        return np.fromiter((scheduler_choice(sched, s) for s in range(n_states)), dtype=np.int64, count=n_states)
    return np.fromiter(
        (sched.get_choice(s).get_deterministic_choice() for s in range(n_states)), dtype=np.int64, count=n_states
    )


def scheduler_choice(sched: Scheduler, state: int) -> int:
    """The scheduler's choice at one state, as an index among the state's choices (0 where Storm
    left it undefined, as :func:`completed` makes it)."""
    c = sched.get_choice(int(state))
    return int(c.get_deterministic_choice()) if c.defined else 0


_COMPARISONS = {"GEQ": ">=", "GREATER": ">", "LEQ": "<=", "LESS": "<"}


MAX_STEP_BOUND = 1_000_000  # a step-bounded property iterates once per step
MAX_STEP_WORK = 20_000_000_000  # step bound x transitions: about a minute of sparse products here
_STEP_BOUND = re.compile(r"(?:U|C|I)\s*(?:<=|<|=)\s*(-?\(?-?\d+\)?)|U\[\s*(-?\d+)\s*,\s*(-?\d+)\s*\]")
_DEFAULT_FILTER = "Obtain the values of the '\"init\"'-states with values described by"


@dataclass
class UserProperty:
    """A property from --property: the quantitative formula to check and, if it had one, its bound."""

    text: str
    formula: Formula
    comparison: str | None
    bound: float | None
    step_bound: int = 0  # the largest step bound in the formula (0: none)
    implicit_direction: bool = False  # a bound without min/max: checked as min (>=) or max (<=)

    @property
    def checked(self) -> str:
        return str(self.formula)


def prepare_property(text: str, prop: Property) -> UserProperty:
    """``P>=0.9 [..]`` becomes ``Pmin=? [..]`` with bound (>=, 0.9): on an MDP a bound without
    min/max must hold for every scheduler. Qualitative and multi-objective formulas are refused."""
    if _DEFAULT_FILTER not in str(prop):
        raise UsageError(
            f"--property {text!r}: filter(...) is not supported",
            hint="twinguard reports the value at the initial state; write the property without filter",
        )
    f = prop.get_raw_formula()
    if "Urew{" in str(f):  # Storm's form of a reward bound, F{"cost"}<=5 or U{"cost"}<=5
        raise UsageError(
            f"--property {text!r} bounds a path by a reward (F{{\"name\"}}<=B): twinguard does not check "
            "reward-bounded formulas (Storm computes them at the initial states only)",
            hint="bound the steps instead (F<=K), or ask for the expected reward with R{\"name\"}",
        )
    if not (f.is_probability_operator_formula or f.is_reward_operator_formula):
        raise UsageError(
            f"--property {text!r} is not a P or R operator",
            hint="write e.g. 'Pmax=? [F \"goal\"]' or 'P>=0.9 [F \"goal\"]'",
        )
    q = f.clone()
    comparison = bound = None
    implicit = False
    if f.has_bound:
        comparison = _COMPARISONS[str(f.comparison_type).split(".")[-1]]
        # as a rational first: evaluated as a double, 9/10 came out as 0.8999999999999999
        bound = float(Fraction(str(f.threshold_expr.evaluate_as_rational())))
        q.remove_bound()
        if not f.has_optimality_type:
            OD = stormpy.logic.OptimizationDirection
            q.set_optimality_type(OD.MINIMIZE if comparison in (">=", ">") else OD.MAXIMIZE)
            implicit = True
    return UserProperty(
        text=text,
        formula=q,
        comparison=comparison,
        bound=bound,
        step_bound=_step_bound(text, f),
        implicit_direction=implicit,
    )


def _step_bound(text: str, formula: Formula) -> int:
    """The largest step bound of a formula; a negative one is refused."""
    found = 0
    for m in _STEP_BOUND.finditer(str(formula)):
        for g in m.groups():
            if g is None:
                continue
            n = int(g.replace("(", "").replace(")", "").replace("--", ""))
            if n < 0:
                raise UsageError(f"--property {text!r}: a step bound must be a non-negative integer, got {n}")
            found = max(found, n)
    return found


def check_user_property(
    model: Model, up: UserProperty, env: Environment, program: Program | None = None
) -> dict[int, Bounds]:
    """The property at every initial state (as PRISM and Storm's command line decide it: over all
    of them), state -> sound bounds, in Storm's order of the initial states. Storm's errors on it
    (an unknown label or reward, P=? without min/max on an MDP) are the property's: exit 2, naming it.
    A property with nested P/R operators is settled soundly (:mod:`._nested`; needs the
    ``program`` the property was parsed against)."""
    if up.step_bound > MAX_STEP_BOUND or up.step_bound * model.nr_transitions > MAX_STEP_WORK:
        raise UsageError(
            f"--property {up.text!r}: a step bound of {up.step_bound} on {model.nr_transitions} "
            f"transitions is about {up.step_bound * model.nr_transitions:.2g} operations",
            hint=f"twinguard checks step bounds up to {MAX_STEP_BOUND} and "
            f"{MAX_STEP_WORK:.0e} step x transition operations",
        )
    f = up.formula
    if f.is_reward_operator_formula and not f.has_reward_model_name() and len(model.reward_models) > 1:
        names = sorted(model.reward_models)
        raise UsageError(
            f"--property {up.text!r} does not name its reward structure, and the model has "
            f"{len(names)}: {', '.join(names)}",
            hint=f"write R{{\"{names[0]}\"}}min=? [...] (or max)",
        )
    r = call(stormpy.model_checking, model, up.formula, environment=env, what=f"checking {up.text}", error=UsageError)
    if not r.is_quantitative():
        raise UsageError(f"--property {up.text!r} has no numerical value")
    rel = rounding(model)
    if is_nested(up.formula):
        if program is None:
            raise ValueError("a nested property needs the program it was parsed against")
        values = {s: float(getattr(r[s], "value", r[s])) for s in initial_states(model)}
        return check_nested(
            model, program, up.formula, env, storm_values=values, rounding=rel, what=f"--property {up.text!r}"
        )
    hint = _UNBOUNDED_PATH if f.is_probability_operator_formula else _UNBOUNDED_REWARD
    return {s: widened(_sound(r[s], f"--property {up.text!r}", hint=hint), rel) for s in initial_states(model)}
