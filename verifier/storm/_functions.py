"""The exact transition functions of a parametric MDP, entry by entry, as polynomials.

Storm builds each matrix entry of a parametric model as a rational function of the parameters.
Reading all of them through Python costs seconds at 10^5 entries, so they are read by class:
entries are grouped by their values at two points of the parameter space (inside every
parameter's admissible range, at irrational-looking fractions, one per parameter and point), one
entry of each group is read exactly from Storm, and the grouping is checked at a third point (each
group's exact function evaluated against Storm's instantiation of every entry in it). A model has a
handful of distinct functions (``q``, ``1 - q``, ``q_a*(1 - q_b)``, ...), so this costs about three
exports, milliseconds. A non-polynomial function (a parameter in a denominator) is kept as text.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from typing import TYPE_CHECKING, Any

import numpy as np

from twinguard.verifier.core.errors import ModelError
from twinguard.verifier.core.polynomials import Polynomial

from ._arrays import export_arrays
from ._calls import STORM_ERRORS

if TYPE_CHECKING:
    from ._model import BuiltModel

# the fractions (in [1/2, 1)) of each parameter's probe scale at the three points: far from the
# dyadic probes and from each other, different for every parameter (q_a and q_b never coincide)
_GOLDEN, _SQRT2, _E = (math.sqrt(5) - 1) / 2, math.sqrt(2) - 1, math.e - 2
CHECK_TOLERANCE = 1e-12  # relative: a group's function against Storm's value of each of its entries


@dataclass
class EntryFunctions:
    """``klass[e]``: the group of entry e (in the CSR order of :func:`export_arrays`);
    ``functions[k]``: group k's exact polynomial (None: not a polynomial, ``texts[k]`` says what it
    is); ``representative[k]``: one entry of group k."""

    parameters: list[str]
    klass: np.ndarray
    functions: list[Polynomial | None]
    texts: list[str]
    representative: np.ndarray

    def of(self, entry: int) -> Polynomial | None:
        return self.functions[int(self.klass[entry])]


def _point(built, j: int) -> dict[str, float]:
    return built.probe(
        {n: 0.5 + 0.5 * (((i + 1) * _GOLDEN + j * _SQRT2 + _E) % 1.0) for i, n in enumerate(built.parameters)}
    )


def _fraction(x) -> Fraction:
    return Fraction(str(x))


def to_polynomial(f, names: list[str]) -> Polynomial | None:
    """Storm's rational function ``f`` as a :class:`Polynomial` in ``names``, or None."""
    n = len(names)
    index = {name: i for i, name in enumerate(names)}
    den = f.denominator
    if not den.is_constant():
        return None
    scale = 1 / _fraction(den.constant_part())
    num = f.numerator
    if num.is_constant():
        return Polynomial.constant(n, _fraction(num.constant_part()) * scale)
    terms = []
    for t in num.polynomial():
        mono = [0] * n
        if not t.is_constant():
            for var, e in t.monomial.exponents:
                mono[index[var.name]] += int(e)
        terms.append((tuple(mono), _fraction(t.coeff) * scale))
    return Polynomial.of(n, terms)


def entry_functions(built) -> EntryFunctions:
    """The exact function of every entry of the parametric ``built`` model (module docstring)."""
    names = list(built.parameters)
    points = [_point(built, j) for j in range(3)]
    arrays = [export_arrays(built.instantiate(p, keep_structure=True, valuations=False)) for p in points]
    a, b, c = (x.matrix for x in arrays)
    if not (np.array_equal(a.indptr, b.indptr) and np.array_equal(a.indices, b.indices)):
        raise ModelError("the model's structure changes inside the parameters' ranges", file=built.source)
    # the pair of values as one integer key: each value's rank among the distinct values at its point
    ranks = [np.unique(x.data, return_inverse=True) for x in (a, b)]
    key = ranks[0][1].ravel().astype(np.int64) * len(ranks[1][0]) + ranks[1][1].ravel()
    _, first, klass = np.unique(key, return_index=True, return_inverse=True)
    klass = klass.ravel()
    tm = built.model.transition_matrix
    functions: list[Polynomial | None] = []
    texts: list[str] = []
    for e in first:
        row = int(np.searchsorted(a.indptr, e, side="right") - 1)
        col = int(a.indices[e])
        f = next(x.value for x in tm.get_row(row) if int(x.column) == col)
        functions.append(to_polynomial(f, names))
        texts.append(str(f))
    at = [points[2][n] for n in names]
    values = np.array([p(at) if p is not None else np.nan for p in functions])
    got = values[klass]
    known = ~np.isnan(got)
    if np.any(np.abs(got[known] - c.data[known]) > CHECK_TOLERANCE * np.maximum(1.0, np.abs(c.data[known]))):
        raise ModelError(
            "twinguard could not tell the model's transition functions apart (two of them agree at two "
            "points of the parameter space)",
            file=built.source,
            hint="please report this model",
        )
    return EntryFunctions(names, klass.astype(np.int64), functions, texts, np.asarray(first, dtype=np.int64))


def origin(built: BuiltModel, row: int, successor: int) -> dict[str, Any]:
    """Where an entry comes from, for a message: the state and action of choice ``row``, the
    successor's valuation, the program's command(s) of the choice, and the updates of the command
    that lead to the successor (all of them where they cannot be evaluated)."""
    model = built.model
    state = int(np.searchsorted(np.asarray(model.nondeterministic_choice_indices), row, side="right") - 1)
    values = built.valuation_of(state)
    target = built.valuation_of(successor)
    commands: list[str] = []
    updates: list[str] = []
    out: dict[str, Any] = {
        "state": values,
        "successor": target,
        "action": " ".join(sorted(model.choice_labeling.get_labels_of_choice(row)))
        if model.has_choice_labeling()
        else "",
        "commands": commands,
        "updates": updates,
    }
    try:
        ids = set(model.choice_origins.as_prism_choice_origins().get_command_set(row))
        flat = built.program.substitute_constants().substitute_formulas()
    except (*STORM_ERRORS, AttributeError):
        return out
    em = flat.expression_manager
    bools = {v.name for v in flat.global_boolean_variables} | {
        v.name for m in flat.modules for v in m.boolean_variables
    }
    subst = {
        em.get_variable(k): (em.boolean(bool(v)) if k in bools else em.integer(int(v)))
        for k, v in values.items()
        if em.has_variable(k)
    }
    for module in flat.modules:
        for command in module.commands:
            if command.global_index not in ids:
                continue
            commands.append(" ".join(str(command).split()))
            for update in command.updates:
                try:
                    after = dict(values)
                    for a in update.assignments:
                        e = a.expression.substitute(subst)
                        after[a.variable.name] = (
                            int(e.evaluate_as_bool()) if a.variable.name in bools else e.evaluate_as_int()
                        )
                    leads = all(after.get(k) == v for k, v in target.items() if k in after)
                except (*STORM_ERRORS, ValueError):
                    leads = True
                if leads:
                    updates.append(" ".join(str(update).split()))
    return out


__all__ = ["EntryFunctions", "entry_functions", "origin", "to_polynomial"]
