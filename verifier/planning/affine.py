"""The parametric MDP as arrays that numpy instantiates in a millisecond.

In twinguard's templates every transition probability and every reward is affine in at most one
parameter (q, 1 - q, c * q, a constant: the wing-damage macro resolves the two panels in separate
sub-steps for that). Probing Storm's instantiator at a few points (inside each parameter's
admissible range: storm._ranges) recovers, per entry, a constant,
a coefficient and the parameter it depends on; a further point checks the affine form exactly. Then
the instantiated matrix at any q is ``const + coef * q[param]``: no Storm call, no export.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from twinguard.verifier import storm
from twinguard.verifier.core import contract

# where the model is probed, as fractions of each parameter's probe scale (storm._ranges: inside
# its admissible range, exact in binary, so the coefficients come out exact; 0.5, 0.25 and 0.3125 +
# 0.0625 i for a parameter whose range ends at 1)
BASE, PROBE, CHECK, CHECK_STEP = 1.0, 0.5, 0.625, 0.125


class NotAffine(ValueError):
    """The model's entries are not affine in one parameter each (the engine needs that)."""


def _split(
    base: np.ndarray, probes: list[np.ndarray], at: np.ndarray, moved: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(const, coef, param) from the entries at the base point (parameter k at ``at[k]``) and with
    one parameter moved each (to ``moved[k]``)."""
    deltas = (
        np.stack([(base - p) / (at[k] - moved[k]) for k, p in enumerate(probes)])
        if probes
        else np.zeros((0, base.size))
    )
    depends = deltas != 0.0
    if (depends.sum(axis=0) > 1).any():
        raise NotAffine("an entry depends on two parameters")
    param = np.where(depends.any(axis=0), depends.argmax(axis=0), -1).astype(np.int64)
    coef = np.where(param >= 0, deltas[np.maximum(param, 0), np.arange(base.size)] if probes else 0.0, 0.0)
    return base - coef * np.append(at, 0.0)[param], coef, param


@dataclass
class AffineModel:
    """CSR pattern, per-entry affine data, per-choice affine costs, labels and actions."""

    parameters: list[str]
    groups: np.ndarray  # int64[S+1]
    indptr: np.ndarray
    indices: np.ndarray
    const: np.ndarray  # float64[nnz]
    coef: np.ndarray
    param: np.ndarray  # int64[nnz], -1: constant
    cost: tuple  # (const, coef, param) per choice
    steps: tuple | None  # the same for the "steps" reward, if the model has it
    goal: np.ndarray
    crash: np.ndarray
    done: np.ndarray
    state_of: np.ndarray  # int64[choices]

    @property
    def n_states(self) -> int:
        return len(self.groups) - 1

    @classmethod
    def of(cls, built) -> AffineModel:
        names = list(built.parameters)
        rewards = (
            (contract.COST, contract.STEPS) if built.program.has_reward_model(contract.STEPS) else (contract.COST,)
        )
        labels = (contract.GOAL, contract.CRASH, contract.DONE)

        def export(point):
            return storm.export_arrays(built.instantiate(point, keep_structure=True), rewards=rewards, labels=labels)

        at, moved = built.probe(BASE), built.probe(PROBE)
        base = export(at)
        probes = [export({**at, k: moved[k]}) for k in names]
        points = np.array([at[n] for n in names]), np.array([moved[n] for n in names])
        for p in probes:
            if not (
                np.array_equal(p.matrix.indices, base.matrix.indices)
                and np.array_equal(p.matrix.indptr, base.matrix.indptr)
            ):
                raise NotAffine("the structure changes with the parameters")
        data = _split(base.matrix.data, [p.matrix.data for p in probes], *points)
        rew = {r: _split(base.rewards[r], [p.rewards[r] for p in probes], *points) for r in rewards}
        m = cls(
            parameters=names,
            groups=base.groups,
            indptr=base.matrix.indptr,
            indices=base.matrix.indices,
            const=data[0],
            coef=data[1],
            param=data[2],
            cost=rew[contract.COST],
            steps=rew.get(contract.STEPS),
            goal=base.labels[contract.GOAL],
            crash=base.labels[contract.CRASH],
            done=base.labels[contract.DONE] | base.labels[contract.GOAL] | base.labels[contract.CRASH],
            state_of=base.state_of_choice,
        )
        q = built.probe({n: CHECK + CHECK_STEP * (i % 3) for i, n in enumerate(names)})
        check = export(q)
        if np.abs(m.matrix(q).data - check.matrix.data).max(initial=0.0) > 4 * np.finfo(float).eps or np.abs(
            m.costs(q) - check.rewards[contract.COST]
        ).max(initial=0.0) > 1e-9 * max(1.0, np.abs(m.cost[0]).max()):
            raise NotAffine("the entries are not affine in the parameters")
        return m

    def _at(self, affine: tuple, q: dict[str, float]) -> np.ndarray:
        const, coef, param = affine
        values = np.array([float(q[n]) for n in self.parameters] + [0.0])
        return const + coef * values[param]

    def matrix(self, q: dict[str, float]) -> sp.csr_matrix:
        """The instantiated choice x state matrix at q (a model numbered like the parametric one)."""
        return sp.csr_matrix(
            (self._at((self.const, self.coef, self.param), q), self.indices, self.indptr),
            shape=(len(self.indptr) - 1, self.n_states),
        )

    def costs(self, q: dict[str, float]) -> np.ndarray:
        return self._at(self.cost, q)

    def step_counts(self, q: dict[str, float]) -> np.ndarray:
        """The "steps" reward per choice at q (a ValueError for a model without it)."""
        if self.steps is None:
            raise ValueError('the model has no "steps" reward')
        return self._at(self.steps, q)
