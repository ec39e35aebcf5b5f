"""A model built once and instantiated many times.

The parametric MDP is built a single time (``build_model[RationalFunction]``); every new valuation
of the parameters goes through Storm's ``ModelInstantiator`` -- no re-render, no re-parse, no
rebuild. Storm's instantiator segfaults on a missing parameter and silently accepts values outside
[0, 1], so every valuation is checked here first.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import stormpy

from generator.errors import ModelError, UsageError

from . import storm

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

    def instantiate(self, valuation: dict[str, float]):
        """A float MDP for the valuation (state valuations re-attached)."""
        self.check_valuation(valuation)
        if not self.is_parametric:
            return self.model
        point = {self.parameters[n]: C(repr(float(v))) for n, v in valuation.items()}
        mdp = storm.run(self.instantiator.instantiate, point, what="instantiating the parametric model")
        return stormpy.transformations.set_state_valuations(mdp, self.model.state_valuations)


def program_variables(prog) -> list[str]:
    names = [v.name for v in prog.global_integer_variables] + [v.name for v in prog.global_boolean_variables]
    for m in prog.modules:
        names += [v.name for v in m.integer_variables] + [v.name for v in m.boolean_variables]
    return names


def build(prism_path: str | Path, constants: dict[str, str] | None = None) -> BuiltModel:
    """Parse and build a PRISM MDP once. Undefined ``double`` constants become parameters; every
    other undefined constant must be given in ``constants``."""
    path = str(prism_path)
    prog = storm.parse_program(path)
    prog = storm.define_constants(prog, constants or {}, path)
    undefined = prog.get_undefined_constants()
    structural = [c.name for c in undefined if str(c.type) != "rational"]
    if structural:
        raise ModelError(f"undefined constant(s) {', '.join(structural)} fix the model's structure",
                         file=path, hint="give them with --const NAME=VALUE")
    options = stormpy.BuilderOptions(build_full=True)
    t0 = time.perf_counter()
    if undefined:
        model = storm.run(stormpy.build_model[stormpy.RationalFunction], prog, options=options,
                          what=f"building the parametric model of {path}")
        params = {v.name: v for v in model.collect_all_parameters()}
        # a declared parameter that no transition uses still needs a value (and is harmless)
        instantiator = storm.run(stormpy.pars.ModelInstantiator, model, what="preparing the instantiator")
    else:
        model = storm.run(stormpy.build_model, prog, options=options, what=f"building the model of {path}")
        params, instantiator = {}, None
    seconds = time.perf_counter() - t0
    declared = [c.name for c in undefined]
    for name in declared:
        if name not in params:
            raise ModelError(f"parameter {name} is declared but no transition depends on it", file=path,
                             hint="remove it, or give it a value with --const")
    return BuiltModel(source=path, program=prog, model=model, parameters=params, instantiator=instantiator,
                      build_seconds=seconds, variables=program_variables(prog))


def describe(path: str | Path, constants: dict[str, str] | None = None, *, with_size: bool = True) -> dict:
    """A structured description of a PRISM file (what ``twinguard inspect`` prints)."""
    path = str(path)
    raw = storm.parse_program(path)
    prog = storm.define_constants(raw, constants or {}, path)
    consts = []
    for c in raw.constants:
        given = (constants or {}).get(c.name)
        consts.append({"name": c.name, "type": str(c.type), "defined": bool(c.defined) or given is not None,
                       "value": str(c.definition) if c.defined else given})
    undefined = [c for c in prog.get_undefined_constants()]
    params = [c.name for c in undefined if str(c.type) == "rational"]
    modules = []
    for m in raw.modules:
        vs = []
        for v in m.integer_variables:
            vs.append({"name": v.name, "type": "int", "range": [str(v.lower_bound_expression),
                                                                 str(v.upper_bound_expression)],
                       "init": str(v.initial_value_expression)})
        for v in m.boolean_variables:
            vs.append({"name": v.name, "type": "bool", "range": None, "init": str(v.initial_value_expression)})
        modules.append({"name": m.name, "variables": vs, "commands": len(m.commands)})
    out = {
        "file": path,
        "type": str(raw.model_type).split(".")[-1].lower(),
        "constants": consts,
        "parameters": params,
        "modules": modules,
        "labels": [{"name": lab.name, "expression": str(lab.expression)} for lab in raw.labels],
        "reward_structures": [r.name for r in raw.reward_models],
        "size": None,
    }
    if with_size:
        built = build(path, constants)
        out["size"] = {**built.size, "parametric": built.is_parametric,
                       "build_seconds": round(built.build_seconds, 4)}
    return out
