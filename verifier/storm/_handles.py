"""The names of Storm's objects as the rest of twinguard holds them: opaque handles.

stormpy ships no type information, so to the type checker every stormpy object is ``Any``; these
aliases say in a signature which object a function takes or returns. They check nothing.
"""

from __future__ import annotations

from typing import Any, TypeAlias

Program: TypeAlias = Any  # a parsed PRISM program (its constants possibly defined)
Model: TypeAlias = Any  # a built sparse model: an MDP or a DTMC, with float, parametric or interval values
Property: TypeAlias = Any  # a parsed property (its formula and name)
Formula: TypeAlias = Any  # a property's formula
Environment: TypeAlias = Any  # solver settings: the sound method and its precision
Scheduler: TypeAlias = Any  # a scheduler Storm extracted from a check
Region: TypeAlias = Any  # a box of parameter values, for parameter lifting
Variable: TypeAlias = Any  # a model's parameter, as a polynomial variable
Hint: TypeAlias = Any  # a model-checker hint: which states to solve, and the others' values

__all__ = ["Program", "Model", "Property", "Formula", "Environment", "Scheduler", "Region", "Variable", "Hint"]
