"""Storm's multi-objective engine: the weighted-sum checker (one deterministic scheduler per weight
vector, a vertex of the Pareto front) and the value of ``multi(R min=? [..], P>=p [..])``."""

from __future__ import annotations

import numpy as np
import stormpy
from stormpy import developer

from ._calls import call
from ._check import initial_state, scheduler_choices, with_precision
from ._handles import Environment, Model, Property
from ._isolate import run_with_timeout


def proposal_environment(precision: float) -> Environment:
    """Storm's standard environment (plain value iteration, relative ``precision``) for the
    weighted-sum checker. Not the sound one: the weighted objective P - w * cost mixes rewards of both
    signs, and Storm's sound value iteration was seen never to converge on it at a weight where two
    schedulers tie (a 4-state model, tests/fuzz/test_regressions.py). The checker only proposes
    schedulers; each one is evaluated exactly and certified on its own chain by the caller."""
    return with_precision(stormpy.Environment(), precision)


class WeightedSum:
    """The weighted-sum checker of a two-objective query ``multi(R min=? [..], Pmax=? [..])``: for a
    weight w on the cost, a memoryless deterministic scheduler that maximises P - w * cost (up to the
    checker's precision: a proposal, which the caller evaluates and certifies)."""

    def __init__(self, mdp: Model, prop: Property, *, precision: float = 1e-10) -> None:
        self.mdp = mdp
        self.env = proposal_environment(precision)
        formula = prop.get_raw_formula()
        self._checker, self._reverse = call(
            developer.create_weight_vector_checker,
            self.env,
            mdp,
            formula,
            True,
            what="preparing the weighted-sum checker",
        )
        self._checker.set_weighted_precision(precision)

    def choices(self, w: float) -> np.ndarray:
        """int64[states]: the optimal scheduler's local choice at every state for cost weight w."""
        call(self._checker.check, self.env, [w, 1.0], what="a weighted-sum check")
        product = self._checker.compute_scheduler()
        sched = self._reverse.create_memory_scheduler_from_product_scheduler(product)
        return scheduler_choices(sched.get_memoryless_scheduler_for_memory_state(0), self.mdp.nr_states)


def multi_value(mdp: Model, prop: Property, *, precision: float, multi_precision: str, timeout: float) -> float:
    """Storm's value of a numerical multi-objective query at the initial state (no sound bounds:
    ``multi_precision`` is its absolute precision; a cross-check, never a certificate). Plain value
    iteration (:func:`proposal_environment`, 1e-10): with Storm's sound environment multi() ran into
    its time limit on monitor steps of the paper's mission that plain value iteration answers in a
    second, values agreeing with the certified optimum. Storm's engine can still fail to terminate
    on degenerate models, so it runs in a child under a time limit (TimeoutError past it)."""
    init = initial_state(mdp, what="Storm's multi() query")

    def compute() -> float:
        env = proposal_environment(min(precision, 1e-10))
        env.modelchecker().multi().precision = stormpy.Rational(multi_precision)
        v = stormpy.model_checking(mdp, prop, environment=env)[init]
        return float(getattr(v, "value", v))

    return run_with_timeout(compute, seconds=timeout, what="Storm's multi() query")
