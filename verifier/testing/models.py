"""A model under test, built once: a PRISM file, PRISM text, a scenario or a generated MDP, parsed
and built by the Storm layer (:func:`twinguard.verifier.storm.build`) and instantiated at each
parameter point the tests ask for. Only its explicit structure is taken from Storm -- states,
choices, probabilities, rewards, labels, state valuations; the values are solved elsewhere
(:mod:`.chain`).

The model needs the labels ``"goal"`` and ``"crash"`` and the reward ``"cost"`` (a ``"done"``
label is used when present: the cost is collected until it, else until goal or crash)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twinguard.generator import Scenario, render_model
from twinguard.verifier import storm
from twinguard.verifier.core.errors import ModelError, UsageError
from twinguard.verifier.planning import Spec

from .generated import GeneratedMDP

ModelSource = str | os.PathLike[str] | Scenario | GeneratedMDP
"""A PRISM file (a path), PRISM text (a ``str`` with a line break), a scenario or a generated MDP."""


@dataclass(frozen=True)
class Explicit:
    """The MDP at one parameter point, as arrays: Storm's build, exported."""

    arrays: storm.ModelArrays
    table: np.ndarray  # int64[states, variables]: each state's variable values
    index: dict[tuple[int, ...], int]  # valuation -> state
    initial: int


class ReferenceModel:
    """A model built once (module docstring); :meth:`at` gives its explicit MDP at a point."""

    def __init__(self, source: ModelSource, *, constants: Mapping[str, object] | None = None) -> None:
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        text = None
        if isinstance(source, Scenario):
            text, self.name = render_model(source), f"scenario {source.name}"
        elif isinstance(source, GeneratedMDP):
            text, self.name = source.text, "a generated MDP"
        elif isinstance(source, str) and "\n" in source:
            text, self.name = source, "PRISM text"
        if text is not None:
            self._tmp = tempfile.TemporaryDirectory(prefix="twinguard-testing-")
            self.path = Path(self._tmp.name) / "model.prism"
            self.path.write_text(text)
        else:
            self.path = Path(os.fspath(source))  # type: ignore[arg-type]
            self.name = str(self.path)
        self.constants = {k: str(v) for k, v in (constants or {}).items()}
        self.built = storm.build(self.path, self.constants)
        program: Any = self.built.program
        spec = Spec()
        if not program.has_label(spec.done):
            spec = spec.without_done()
        if not storm.has_labels_and_reward(program, (spec.goal, spec.crash), spec.reward):
            raise ModelError(
                f'{self.name} needs the labels "{spec.goal}" and "{spec.crash}" and the reward "{spec.reward}"',
                file=str(self.path),
            )
        self.spec = spec
        self._choices: dict[tuple[int, ...], list[str]] | None = None
        self._done: set[tuple[int, ...]] = set()

    @property
    def parameters(self) -> list[str]:
        return list(self.built.parameters)

    @property
    def variables(self) -> list[str]:
        """The state variables, in the order a valuation tuple lists them."""
        return list(self.built.variables)

    def show(self, key: tuple[int, ...]) -> str:
        """A state as a message names it: ``(x=1, y=0)``."""
        return "(" + ", ".join(f"{v}={x}" for v, x in zip(self.variables, key)) + ")"

    def point(self, params: Mapping[str, float] | None) -> dict[str, float]:
        """The parameter values, checked: every parameter once, each a probability in [0, 1]."""
        q = {k: float(v) for k, v in (params or {}).items()}
        if self.parameters:
            self.built.check_valuation(q)
        elif q:
            raise UsageError(f"{', '.join(q)} is not a parameter of {self.name}: it has none")
        return q

    def at(self, params: Mapping[str, float] | None = None) -> Explicit:
        """The explicit MDP at ``params`` (a point strictly inside (0, 1) keeps the parametric
        model's structure; 0 or 1 removes the transitions they zero, as a build at those values)."""
        q = self.point(params)
        mdp = self.built.instantiate(q) if self.parameters else self.built.model
        arrays = storm.export_arrays(mdp, rewards=(self.spec.reward,), labels=self.spec.labels)
        table = storm.state_values(mdp, self.built.program, self.built.variables)
        index = {tuple(row): i for i, row in enumerate(table.tolist())}
        return Explicit(arrays, table, index, int(np.flatnonzero(arrays.initial)[0]))

    def state(self, explicit: Explicit, valuation: Mapping[str, int] | None) -> int:
        """The state with these variable values (variables left out keep their initial value)."""
        if not valuation:
            return explicit.initial
        unknown = sorted(set(valuation) - set(self.variables))
        if unknown:
            raise UsageError(
                f"from_state: {', '.join(unknown)} is not a variable of {self.name}",
                hint=f"variables: {', '.join(self.variables)}",
            )
        init = explicit.table[explicit.initial]
        key = tuple(int(valuation.get(v, init[i])) for i, v in enumerate(self.variables))
        if key not in explicit.index:
            raise UsageError(f"from_state {self.show(key)} is not a reachable state of {self.name}")
        return explicit.index[key]

    def choices(self) -> dict[tuple[int, ...], list[str]]:
        """Every state -> the names of its choices (an unlabelled command's as ``choiceK``), at
        parameters strictly inside (0, 1)."""
        if self._choices is None:
            ex = self.at({p: 0.5 for p in self.parameters})
            self._choices = {
                tuple(int(v) for v in ex.table[s]): choice_names(ex.arrays, s) for s in range(ex.arrays.n_states)
            }
            a = ex.arrays
            done = a.labels[self.spec.goal] | a.labels[self.spec.crash]
            self._done = {tuple(int(v) for v in ex.table[s]) for s in np.flatnonzero(done)}
        return self._choices

    def decisions(self) -> dict[tuple[int, ...], list[str]]:
        """The states with a decision to make -- neither goal nor crash, and more than one choice --
        and the actions each offers: what a scheduler must give (a state with one choice takes it)."""
        choices = self.choices()
        return {k: names for k, names in choices.items() if len(names) > 1 and k not in self._done}


def choice_names(arrays: storm.ModelArrays, state: int) -> list[str]:
    """The names of a state's choices, in order (``choiceK`` for an unlabelled command)."""
    lo, hi = int(arrays.groups[state]), int(arrays.groups[state + 1])
    return [arrays.action_of(c) or f"choice{c - lo}" for c in range(lo, hi)]


def reference_model(
    source: ModelSource | ReferenceModel, *, constants: Mapping[str, object] | None = None
) -> ReferenceModel:
    """The model built once for many evaluations (a :class:`ReferenceModel` is returned as it is).
    Build it once per test module: every helper of :mod:`twinguard.testing` takes it in place of
    the source."""
    if isinstance(source, ReferenceModel):
        if constants:
            raise UsageError("constants are fixed when a ReferenceModel is built")
        return source
    return ReferenceModel(source, constants=constants)
