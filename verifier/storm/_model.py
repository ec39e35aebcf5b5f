"""A model built once and instantiated many times.

The parametric MDP is built a single time (``build_model[RationalFunction]``); every new valuation
of the parameters goes through Storm's ``ModelInstantiator`` -- no re-render, no re-parse, no
rebuild. Storm's instantiator segfaults on a missing parameter and silently accepts values outside
[0, 1], so every valuation is checked here first. How Storm builds the program (the exploration
checks of a double build, the parametric build) is :mod:`._building`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import stormpy

from twinguard.verifier.core.errors import ModelError, UsageError, show_names
from twinguard.verifier.core.options import check_probability

from ._arrays import check_stochastic, state_values
from ._building import build_float, build_parametric
from ._calls import call
from ._handles import Model, Program, Property, Variable
from ._program import (
    check_assigned_ranges,
    define_constants,
    parameter_names,
    parse_program,
    parse_properties,
    program_variables,
)
from ._ranges import parameter_ranges
from ._ranges import probe as probe_between
from ._rewards import check_finite, with_zero_rewards

if TYPE_CHECKING:
    from ._functions import EntryFunctions

C = stormpy.RationalFunctionCoefficient


@dataclass
class BuiltModel:
    """The PRISM program, its built (parametric or plain) MDP and the instantiator."""

    source: str
    program: Program
    model: Model  # a parametric MDP or a plain one
    parameters: dict[str, Variable]  # name -> stormpy Variable (empty for plain models)
    instantiator: Any | None  # Storm's ModelInstantiator of the parametric model (None for plain models)
    build_seconds: float
    variables: list[str] = field(default_factory=list)
    properties: dict[str, Property] = field(default_factory=dict)  # key (its text, or FILE:"name") -> parsed
    valuation: dict[str, float] | None = None  # the parameter values substituted at build time (a plain build)
    # twinguard's own templates use only q and 1-q: every instantiation in [0, 1] is stochastic
    stochastic_by_construction: bool = False
    # each parameter's admissible range (storm._ranges: where it may be probed), exact
    ranges: dict = field(default_factory=dict)
    _table: np.ndarray | None = field(default=None, repr=False)
    _index: dict[tuple[int, ...], int] = field(default_factory=dict, repr=False)
    _functions: EntryFunctions | None = field(default=None, repr=False)

    @property
    def is_parametric(self) -> bool:
        return bool(self.parameters)

    @property
    def parameter_names(self) -> list[str]:
        """The model's parameters: open ones, or those substituted at build time."""
        return list(self.parameters) if self.parameters else list(self.valuation or {})

    @property
    def size(self) -> dict[str, int]:
        return {
            "states": self.model.nr_states,
            "transitions": self.model.nr_transitions,
            "choices": self.model.nr_choices,
        }

    def admissible(self, name: str) -> tuple[float, float]:
        """The interval of values of parameter ``name`` at which the model is one (storm._ranges)."""
        lo, hi = self.ranges.get(name, (0, 1))
        return float(lo), float(hi)

    def probe(self, t: float | dict[str, float] = 1.0) -> dict[str, float]:
        """A valuation strictly inside every parameter's admissible range, at fraction ``t`` in [1/2, 1]
        (one for all, or per parameter): where twinguard instantiates the model at a point of its
        own choosing (storm._ranges)."""
        out = {}
        for n in self.parameters:
            lo, hi = self.ranges.get(n, (0, 1))
            out[n] = probe_between(lo, hi, t[n] if isinstance(t, dict) else t)
        return out

    def check_valuation(self, valuation: dict[str, float]) -> None:
        _check_values(valuation, list(self.parameters))

    def instantiate(
        self, valuation: dict[str, float], *, keep_structure: bool = False, valuations: bool = True
    ) -> Model:
        """A float MDP for the valuation (state valuations re-attached unless ``valuations`` is
        False: checking needs none, and re-attaching them is a few milliseconds at every step).

        ``keep_structure``: always go through the instantiator, so the states and choices keep the
        parametric model's numbering even at 0 or 1 (zero-probability edges stay in the matrix).
        Fit for sampling a simulation; not for model checking, whose graph analyses count edges."""
        self.check_valuation(valuation)
        if not self.is_parametric or self.instantiator is None:  # a plain model (parametric ones have both)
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
        if not valuations:
            return mdp
        return stormpy.transformations.set_state_valuations(mdp, self.model.state_valuations)

    def functions(self) -> EntryFunctions:
        """The exact function of every matrix entry (storm._functions.EntryFunctions), read once."""
        if self._functions is None:
            from ._functions import entry_functions

            self._functions = entry_functions(self)
        return self._functions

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
        """The state with these variable values; a variable left out keeps its initial value (the
        value all initial states give it: one that they disagree on must be given)."""
        table = self.state_table()
        unknown = sorted(set(valuation) - set(self.variables))
        if unknown:
            raise UsageError(
                f"{what}: {show_names(unknown)} is not a variable of the model",
                hint=f"variables: {', '.join(self.variables)}",
            )
        starts = table[[int(s) for s in self.model.initial_states]]
        ambiguous = [v for i, v in enumerate(self.variables) if v not in valuation and len(set(starts[:, i])) > 1]
        if ambiguous:
            raise UsageError(
                f"{what} leaves out {show_names(ambiguous)}, whose initial value differs between the "
                f"model's {len(starts)} initial states",
                hint=f"give {', '.join(f'{v}=...' for v in ambiguous)} too",
            )
        init = starts[0]
        key = tuple(int(valuation[v]) if v in valuation else int(init[i]) for i, v in enumerate(self.variables))
        if key not in self._index:
            shown = ", ".join(f"{v}={k}" for v, k in zip(self.variables, key))
            raise UsageError(
                f"{what} ({shown}) is not a reachable state of the model",
                hint="check the values against the model's variable ranges and dynamics",
            )
        return self._index[key]

    def build_at(self, valuation: dict[str, float]) -> Model:
        """A float MDP built from the program with the parameters substituted (a full rebuild)."""
        self.check_valuation(valuation)
        prog = define_constants(self.program, {n: repr(float(v)) for n, v in valuation.items()}, self.source)
        return with_zero_rewards(build_float(prog, self.source, list(self.properties.values())))


def with_initial_state(mdp: Model, state: int) -> Model:
    """Make ``state`` the only initial state of an instantiated MDP (in place; returns it). Every
    check then runs from there: re-verification from the mission's current state."""
    if not 0 <= state < mdp.nr_states:
        raise UsageError(f"state {state} is not a state of the model ({mdp.nr_states} states)")
    mdp.set_initial_states(stormpy.developer.storage.BitVector(mdp.nr_states, [int(state)]))
    return mdp


def build(
    prism_path: str | Path,
    constants: dict[str, str] | None = None,
    properties: tuple[str, ...] = (),
    *,
    values: dict[str, float] | None = None,
    program: Program | None = None,
    stochastic_by_construction: bool = False,
) -> BuiltModel:
    """Parse and build a PRISM MDP once. Undefined ``double`` constants are parameters; every other
    undefined constant must be given in ``constants``. ``properties`` that use expressions (not only
    labels) must be known at build time so that Storm labels the states they need.

    Without ``values`` the parameters stay open: a parametric MDP that :meth:`BuiltModel.instantiate`
    instantiates for each valuation. With ``values`` (one per parameter) they are substituted like
    constants everywhere -- in guards, formulas, labels, rewards and the properties, not only in the
    probabilities -- and a plain MDP is built: what a single check needs. ``program``: the file
    already parsed (with ``constants`` defined), to parse it once."""
    path = str(prism_path)
    prog = program if program is not None else define_constants(parse_program(path), constants or {}, path)
    check_structure_defined(prog, path)
    undefined = prog.get_undefined_constants()
    keyed = parse_properties(tuple(properties), prog)
    keys, parsed = [k for k, _ in keyed], [p for _, p in keyed]
    t0 = time.perf_counter()
    valuation: dict[str, float] | None = None
    if values is not None:
        declared = parameter_names(prog)
        _check_values(values, declared)
        valuation = {name: float(values[name]) for name in declared}
        prog, parsed = define_constants(prog, {k: repr(v) for k, v in valuation.items()}, path, parsed)
        undefined = []
    params: dict[str, Variable] = {}
    instantiator = None
    ranges: dict = {}
    if undefined:
        model, params, instantiator = build_parametric(prog, path, parsed, undefined)
        ranges = parameter_ranges(prog)
    else:
        model = with_zero_rewards(build_float(prog, path, parsed))
        check_finite(model, path)
    seconds = time.perf_counter() - t0
    return BuiltModel(
        source=path,
        program=prog,
        model=model,
        parameters=params,
        instantiator=instantiator,
        build_seconds=seconds,
        variables=program_variables(prog),
        properties=dict(zip(keys, parsed)),
        valuation=valuation,
        stochastic_by_construction=stochastic_by_construction,
        ranges=ranges,
    )


def check_structure_defined(prog: Program, path: str, *, otherwise: str | None = None) -> None:
    """Every undefined constant but the ``double`` parameters must have been given a value, and no
    command assigns a variable of a one-value range (:func:`check_assigned_ranges`). ``otherwise``:
    what else the user may do, added to the hint (``inspect``: not build the model)."""
    structural = [c.name for c in prog.get_undefined_constants() if str(c.type) != "rational"]
    if structural:
        one = len(structural) == 1
        names = ", ".join(structural)
        give = " ".join(f"--const {n}=VALUE" for n in structural)
        raise ModelError(
            f"the constant{'' if one else 's'} {names} {'has' if one else 'have'} no value, and the model cannot "
            "be built without "
            f"{'it' if one else 'them'} (only an undefined double constant can stay a parameter)",
            file=path,
            hint=f"give {'it' if one else 'them'} with {give}" + (f", or {otherwise}" if otherwise else ""),
        )
    check_assigned_ranges(prog, path)


def _check_values(values: dict[str, float], declared: list[str]) -> None:
    missing = sorted(set(declared) - set(values))
    if missing:
        raise UsageError(
            f"no value for parameter(s) {', '.join(missing)}",
            hint="give every parameter a value (an estimator or --q-gen/--q-agg)",
        )
    extra = sorted(set(values) - set(declared))
    if extra:
        raise UsageError(
            f"{', '.join(extra)} is not a parameter of this model", hint=f"parameters: {', '.join(declared) or 'none'}"
        )
    for name, v in values.items():
        check_probability(v, f"parameter {name}")
