"""A model built once and instantiated many times.

The parametric MDP is built a single time (``build_model[RationalFunction]``); every new valuation
of the parameters goes through Storm's ``ModelInstantiator`` -- no re-render, no re-parse, no
rebuild. Storm's instantiator segfaults on a missing parameter and silently accepts values outside
[0, 1], so every valuation is checked here first.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import stormpy
import stormpy.pars  # noqa: F401  (registers stormpy.pars)

from verifier.core.errors import ModelError, UsageError

from ._arrays import check_stochastic, state_values
from ._log import call, storm_log
from ._program import define_constants, parse_program, parse_property, program_variables

C = stormpy.RationalFunctionCoefficient


@dataclass
class BuiltModel:
    """The PRISM program, its built (parametric or plain) MDP and the instantiator."""

    source: str
    program: object
    model: object                      # SparseParametricMdp or SparseMdp
    parameters: dict                   # name -> stormpy Variable (empty for plain models)
    instantiator: object | None
    build_seconds: float
    variables: list[str] = field(default_factory=list)
    properties: dict = field(default_factory=dict)   # property text -> parsed Property (built with)
    # twinguard's own templates use only q and 1-q: every instantiation in [0, 1] is stochastic
    stochastic_by_construction: bool = False
    _table: object = field(default=None, repr=False)
    _index: dict = field(default_factory=dict, repr=False)

    @property
    def is_parametric(self) -> bool:
        return bool(self.parameters)

    @property
    def size(self) -> dict:
        return {"states": self.model.nr_states, "transitions": self.model.nr_transitions,
                "choices": self.model.nr_choices}

    def check_valuation(self, valuation: dict[str, float]) -> None:
        missing = sorted(set(self.parameters) - set(valuation))
        if missing:
            raise UsageError(f"no value for parameter(s) {', '.join(missing)}",
                             hint="give every parameter a value (an estimator or --q-gen/--q-agg)")
        extra = sorted(set(valuation) - set(self.parameters))
        if extra:
            raise UsageError(f"{', '.join(extra)} is not a parameter of this model",
                             hint=f"parameters: {', '.join(self.parameters) or 'none'}")
        for name, v in valuation.items():
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or not 0.0 <= v <= 1.0:
                raise UsageError(f"parameter {name} = {v!r} is not a probability in [0, 1]")

    def instantiate(self, valuation: dict[str, float], *, keep_structure: bool = False):
        """A float MDP for the valuation (state valuations re-attached).

        ``keep_structure``: always go through the instantiator, so the states and choices keep the
        parametric model's numbering even at 0 or 1 (zero-probability edges stay in the matrix).
        Fit for sampling a simulation; not for model checking, whose graph analyses count edges."""
        self.check_valuation(valuation)
        if not self.is_parametric:
            return self.model
        if not keep_structure and any(float(v) in (0.0, 1.0) for v in valuation.values()):
            # 0 or 1 removes transitions: the graph changes, and an instantiated model would keep
            # zero-probability edges that Storm's graph analyses count as edges. Build it instead.
            return self.build_at(valuation)
        point = {self.parameters[n]: C(repr(float(v))) for n, v in valuation.items()}
        mdp = call(self.instantiator.instantiate, point, what="instantiating the parametric model")
        if not self.stochastic_by_construction:
            # a user's pMDP can turn 2*p or p + p into a "probability" outside [0, 1]
            check_stochastic(mdp, self.source, valuation=valuation)
        return stormpy.transformations.set_state_valuations(mdp, self.model.state_valuations)

    def same_structure(self, valuation: dict[str, float]) -> bool:
        """Does :meth:`instantiate` keep the parametric model's state numbering for this valuation?"""
        return not self.is_parametric or all(0.0 < float(v) < 1.0 for v in valuation.values())

    def state_table(self) -> np.ndarray:
        """int64[states, variables]: every state's variable values (booleans as 0/1), in
        :attr:`variables` order; computed once."""
        if self._table is None:
            self._table = state_values(self.model, self.program, self.variables)
            self._index = {tuple(row): i for i, row in enumerate(self._table.tolist())}
        return self._table

    def valuation_of(self, state: int) -> dict[str, int]:
        return dict(zip(self.variables, (int(v) for v in self.state_table()[state])))

    def state_index(self, valuation: dict[str, int], *, what: str = "state") -> int:
        """The state with these variable values; a variable left out keeps its initial value."""
        table = self.state_table()
        unknown = sorted(set(valuation) - set(self.variables))
        if unknown:
            raise UsageError(f"{what}: {', '.join(unknown)} is not a variable of the model",
                             hint=f"variables: {', '.join(self.variables)}")
        init = table[self.model.initial_states[0]]
        key = tuple(int(valuation[v]) if v in valuation else int(init[i]) for i, v in enumerate(self.variables))
        if key not in self._index:
            shown = ", ".join(f"{v}={k}" for v, k in zip(self.variables, key))
            raise UsageError(f"{what} ({shown}) is not a reachable state of the model",
                             hint="check the values against the model's variable ranges and dynamics")
        return self._index[key]

    def build_at(self, valuation: dict[str, float]):
        """A float MDP built from the program with the parameters substituted (a full rebuild)."""
        self.check_valuation(valuation)
        prog = define_constants(self.program, {n: repr(float(v)) for n, v in valuation.items()}, self.source)
        return _build_float(prog, self.source, list(self.properties.values()))


def with_initial_state(mdp, state: int):
    """Make ``state`` the only initial state of an instantiated MDP (in place; returns it). Every
    check then runs from there: re-verification from the mission's current state."""
    if not 0 <= state < mdp.nr_states:
        raise UsageError(f"state {state} is not a state of the model ({mdp.nr_states} states)")
    mdp.set_initial_states(stormpy.developer.storage.BitVector(mdp.nr_states, [int(state)]))
    return mdp


def _options(properties: list):
    if len(properties) == 1:
        # With exactly one formula Storm's builder makes that formula's target states absorbing,
        # which changes the state space under every other query; two formulas switch that off.
        properties = properties * 2
    return stormpy.BuilderOptions(properties, build_full=True) if properties else stormpy.BuilderOptions(build_full=True)


def _build_float(prog, path: str, properties: list):
    """A double MDP, with Storm's exploration checks (variable bounds, initial values, deadlocks
    are errors). Those checks add up a row's probabilities in doubles and can reject a row that
    sums to exactly one (1/3 + 2/3); the row sums are then checked exactly on a rational build."""
    options = _options(properties)
    options.set_exploration_checks()
    with storm_log():
        try:
            return stormpy.build_model(prog, options=options)
        except RuntimeError as e:
            if not re.search(r"do not s(u|o)me? to one", str(e)):   # Storm spells it both ways
                return call(stormpy.build_model, prog, options=options, what=f"building {path}",
                                 error=ModelError, file=path)
    exact = _options(properties)
    exact.set_exploration_checks()
    call(stormpy.build_model[stormpy.Rational], prog, options=exact, what=f"checking {path} exactly",
              error=ModelError, file=path)
    return call(stormpy.build_model, prog, options=_options(properties), what=f"building {path}",
                     error=ModelError, file=path)


def build(prism_path: str | Path, constants: dict[str, str] | None = None,
          properties: tuple[str, ...] = (), *, stochastic_by_construction: bool = False) -> BuiltModel:
    """Parse and build a PRISM MDP once. Undefined ``double`` constants become parameters; every
    other undefined constant must be given in ``constants``. ``properties`` that use expressions
    (not only labels) must be known at build time so that Storm labels the states they need."""
    path = str(prism_path)
    prog = parse_program(path)
    prog = define_constants(prog, constants or {}, path)
    undefined = prog.get_undefined_constants()
    structural = [c.name for c in undefined if str(c.type) != "rational"]
    if structural:
        raise ModelError(f"undefined constant(s) {', '.join(structural)} fix the model's structure",
                         file=path, hint="give them with --const NAME=VALUE")
    parsed = {text: parse_property(text, prog) for text in properties}
    t0 = time.perf_counter()
    if undefined:
        options = _options(list(parsed.values()))
        options.set_exploration_checks()   # symbolic: rejects probabilities that do not sum to one
        model = call(stormpy.build_model[stormpy.RationalFunction], prog, options=options,
                          what=f"building the parametric model of {path}", error=ModelError, file=path)
        # Storm hands the parameters over as a set (its order varies with the process's history):
        # keep the program's declaration order, so that every order derived from them (estimates,
        # reports, prediction classes) is the same on every build
        found = {v.name: v for v in model.collect_all_parameters()}
        order = [c.name for c in undefined if c.name in found] + sorted(set(found) - {c.name for c in undefined})
        params = {name: found[name] for name in order}
        # a declared parameter that no transition uses still needs a value (and is harmless)
        instantiator = call(stormpy.pars.ModelInstantiator, model, what="preparing the instantiator")
    else:
        # (Storm's exploration checks on double models reject rows that do sum to one after
        # rounding, so float models are checked with numpy instead.)
        model = _build_float(prog, path, list(parsed.values()))
        params, instantiator = {}, None
    seconds = time.perf_counter() - t0
    declared = [c.name for c in undefined]
    for name in declared:
        if name not in params:
            raise ModelError(f"parameter {name} is declared but no transition depends on it", file=path,
                             hint="remove it, or give it a value with --const")
    return BuiltModel(source=path, program=prog, model=model, parameters=params, instantiator=instantiator,
                      build_seconds=seconds, variables=program_variables(prog), properties=parsed,
                      stochastic_by_construction=stochastic_by_construction)
