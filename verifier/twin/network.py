"""The digital twin's dynamic network in numpy: the forward filter, the expected Bernoulli counts of
one step and the simulated trajectory; the damage dynamics (:mod:`.dynamics`) and the prediction
of the damage state under a policy (:mod:`.forecast`) are re-exported here.

State: a pair of damage levels (i1, i2), flattened as d = levels * i1 + i2 (:mod:`.dynamics`).
Per slice the paper's network (section 2) has the digital state D_t, the observation O_t (the
estimator's output, with likelihood C[o, d] = p(O_t = o | D_t = d)) and the manoeuvre U_t; edges
D_t -> O_t, D_{t-1} -> D_t, U_{t-1} -> D_t and, for prediction, D_t -> U_t through the policy
pi_t(u | d).

Manoeuvre classes are named (e.g. {"gentle": q_gen, "aggressive": q_agg}), each with its transition
matrix T_u.  Arrays indexed by class follow the order of the ``qs`` mapping.

This is the production path; :mod:`.pgmpy_network` computes the same filter and prediction by exact
variable elimination on the unrolled network, as a slow reference.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from functools import lru_cache
from typing import NamedTuple, TypeAlias

import numpy as np
from numpy.typing import ArrayLike

from twinguard.verifier.core.errors import UsageError

from ._checks import (
    check_distribution,
    check_levels,
    check_likelihood,
    check_q,
    check_qs,
    class_of,
    levels_of_size,
    observation_index,
    state_index,
)
from .dynamics import level_transition, panel_matrix, state_levels, transition, transitions
from .forecast import Prediction, policy_arrays, predict

ActionClass: TypeAlias = "str | int"  # a manoeuvre class: its name, or its position in qs
StateLike: TypeAlias = "int | Iterable[int]"  # a state or observation: a flat index or a level pair (i1, i2)

__all__ = [
    "state_index",
    "state_levels",
    "panel_matrix",
    "transition",
    "Filter",
    "filter_sequence",
    "ExpectedTrials",
    "expected_trials",
    "LevelTrials",
    "level_transition",
    "expected_level_trials",
    "simulate_trajectory",
    "Prediction",
    "policy_arrays",
    "predict",
]


# ---- numpy forward filter -------------------------------------------------------------------------
class Filter:
    """Forward filter b_t ∝ C[o_t, :] * (b_{t-1} @ T_{u_{t-1}}), with history."""

    def __init__(self, b0: ArrayLike, C: ArrayLike, qs: Mapping[str, float]) -> None:
        b0 = np.asarray(b0, dtype=float)
        self.levels = levels_of_size(b0.size, "the prior belief b0")
        self.n = b0.size
        self._b = check_distribution(b0, "the prior belief b0", self.n).copy()
        self.C = check_likelihood(C, self.n)
        self.qs = check_qs(qs)
        self._T = transitions(self.qs, self.levels)
        self._history = [self._b.copy()]
        self.actions: list[str] = []
        self.observations: list[int] = []
        self.log_evidence = 0.0  # log p(o_1..o_t | u_0..u_{t-1})

    @property
    def belief(self) -> np.ndarray:
        return self._b.copy()

    @property
    def t(self) -> int:
        return len(self.actions)

    @property
    def history(self) -> np.ndarray:
        """(t + 1, n) filtered beliefs b_0 .. b_t."""
        return np.array(self._history)

    def set_rates(self, qs: Mapping[str, float]) -> None:
        """Replace the per-class q (e.g. after a Beta update); later steps use the new rates."""
        self.qs = check_qs(qs)
        self._T = transitions(self.qs, self.levels)

    def predicted(self, action_class: ActionClass) -> np.ndarray:
        """One-step prior predictive b_{t-1} @ T_u (before the observation)."""
        return self._b @ self._T[class_of(action_class, self.qs)]

    def step(self, action_class: ActionClass, observation: StateLike) -> np.ndarray:
        """Apply manoeuvre ``action_class`` then assimilate ``observation``; return the new belief."""
        u = class_of(action_class, self.qs)
        o = observation_index(observation, self.n, self.levels)
        unnorm = self.C[o] * (self._b @ self._T[u])
        z = float(unnorm.sum())
        if not z > 0.0 or not math.isfinite(z):
            raise UsageError(
                f"observation {o} {divmod(o, self.levels)} at step {self.t + 1} is "
                "impossible under the predicted belief (p(o | past) = 0)",
                hint="smooth the likelihood (Confusion.likelihood(smoothing > 0)) or check the manoeuvre sequence",
            )
        self._b = unnorm / z
        self.log_evidence += math.log(z)
        self._history.append(self._b.copy())
        self.actions.append(u)
        self.observations.append(o)
        return self._b.copy()


def filter_sequence(
    b0: ArrayLike,
    C: ArrayLike,
    qs: Mapping[str, float],
    actions: Sequence[ActionClass],
    observations: Sequence[StateLike],
) -> np.ndarray:
    """Filtered beliefs (T + 1, n): b_0 = b0 and b_t = p(D_t | o_1..o_t, u_0..u_{t-1})."""
    if len(actions) != len(observations):
        raise UsageError(
            f"{len(actions)} actions but {len(observations)} observations",
            hint="action u_{t-1} precedes observation o_t: give one of each per step",
        )
    f = Filter(b0, C, qs)
    for u, o in zip(actions, observations):
        f.step(u, o)
    return f.history


# ---- expected Bernoulli counts ----------------------------------------------------------------------
class ExpectedTrials(NamedTuple):
    """Expected outcome of one step's Bernoulli trials given an uncertain state estimate.

    successes[i] = p(panel i advanced in this step | o_1..o_t), trials[i] = p(panel i was below the
    failure level before the step | o_1..o_t) (only then is the step a trial of q), both under the
    two-slice posterior; posterior = the filtered belief b_t.
    """

    successes: np.ndarray
    trials: np.ndarray
    posterior: np.ndarray


@lru_cache(maxsize=8)
def _advance_masks(levels: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    i1, i2 = np.divmod(np.arange(levels * levels), levels)
    adv1 = i1[None, :] == i1[:, None] + 1
    adv2 = i2[None, :] == i2[:, None] + 1
    below1 = i1 < levels - 1
    below2 = i2 < levels - 1
    return adv1, adv2, below1, below2


def expected_trials(
    b_prev: ArrayLike, action_class: ActionClass, q: float | Mapping[str, float], C: ArrayLike, obs: StateLike
) -> ExpectedTrials:
    """Posterior expected Bernoulli counts of the step t-1 -> t under manoeuvre ``action_class``.

    The two-slice posterior is p(D_{t-1} = d, D_t = d' | o_1..o_t) ∝ b_prev(d) T_u(d, d') C[o_t, d'],
    with b_prev = p(D_{t-1} | o_1..o_{t-1}).  ``q`` is the class's rate (a number) or the mapping
    class -> q.  The monitor feeds these to Be(a + E[y], b + 1 - E[y]) -- or, counting only steps in
    which the panel could still advance, Be(a + E[y], b + trials - E[y]) -- a fractional-count
    approximation of the exact (mixture) posterior.
    """
    b_prev = np.asarray(b_prev, dtype=float)
    levels = levels_of_size(b_prev.size, "b_prev")
    n = b_prev.size
    b_prev = check_distribution(b_prev, "b_prev", n)
    C = check_likelihood(C, n)
    if isinstance(q, Mapping):
        qs = check_qs(q)
        rate = qs[class_of(action_class, qs)]
    else:
        rate = check_q(q, f"q of class {action_class!r}")
    o = observation_index(obs, n, levels)
    joint = b_prev[:, None] * transition(rate, levels) * C[o][None, :]
    z = float(joint.sum())
    if not z > 0.0 or not math.isfinite(z):
        raise UsageError(
            f"observation {o} is impossible after manoeuvre {action_class!r} from b_prev",
            hint="smooth the likelihood (Confusion.likelihood(smoothing > 0))",
        )
    joint /= z
    adv1, adv2, below1, below2 = _advance_masks(levels)
    prev = joint.sum(axis=1)
    trials = np.array([prev[below1].sum(), prev[below2].sum()])
    successes = np.minimum(np.array([joint[adv1].sum(), joint[adv2].sum()]), trials)
    return ExpectedTrials(np.clip(successes, 0.0, 1.0), np.clip(trials, 0.0, 1.0), joint.sum(axis=0))


class LevelTrials(NamedTuple):
    """Expected counts of one step split by the panels' levels before it: ``successes[i, z]`` =
    p(panel i was at level z and advanced | o_1..o_t), ``trials[i, z]`` = p(panel i was at level z
    | o_1..o_t), for z in 0..levels-2 (the levels below failure); posterior = the filtered belief."""

    successes: np.ndarray
    trials: np.ndarray
    posterior: np.ndarray


def expected_level_trials(b_prev: ArrayLike, rates: ArrayLike, C: ArrayLike, obs: StateLike) -> LevelTrials:
    """:func:`expected_trials` for a state-dependent rate (``rates[z]`` at level z), with the counts
    split by the level each panel was at before the step -- the two-slice posterior's marginals."""
    b_prev = np.asarray(b_prev, dtype=float)
    levels = levels_of_size(b_prev.size, "b_prev")
    n = b_prev.size
    b_prev = check_distribution(b_prev, "b_prev", n)
    C = check_likelihood(C, n)
    o = observation_index(obs, n, levels)
    joint = b_prev[:, None] * level_transition(rates, levels) * C[o][None, :]
    z = float(joint.sum())
    if not z > 0.0 or not math.isfinite(z):
        raise UsageError(
            f"observation {o} is impossible after the manoeuvre from b_prev",
            hint="smooth the likelihood (Confusion.likelihood(smoothing > 0))",
        )
    joint /= z
    adv1, adv2, _, _ = _advance_masks(levels)
    prev = joint.sum(axis=1).reshape(levels, levels)
    moved1 = (joint * adv1).sum(axis=1).reshape(levels, levels)
    moved2 = (joint * adv2).sum(axis=1).reshape(levels, levels)
    trials = np.array([prev.sum(axis=1)[:-1], prev.sum(axis=0)[:-1]])
    successes = np.array([moved1.sum(axis=1)[:-1], moved2.sum(axis=0)[:-1]])
    trials = np.clip(trials, 0.0, 1.0)
    return LevelTrials(np.clip(np.minimum(successes, trials), 0.0, 1.0), trials, joint.sum(axis=0))


def simulate_trajectory(
    d0: StateLike,
    qs: Mapping[str, float],
    actions: Sequence[ActionClass],
    rng: np.random.Generator,
    C: ArrayLike | None = None,
    levels: int = 9,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Sample true states d_0..d_T under the manoeuvres and, if C is given, observations o_1..o_T.

    Returns (states (T+1,), observations (T,) or None).
    """
    levels = check_levels(levels)
    qs = check_qs(qs)
    n = levels * levels
    if not isinstance(rng, np.random.Generator):
        raise UsageError("simulate_trajectory needs rng=numpy.random.default_rng(seed)")
    Cm = check_likelihood(C, n) if C is not None else None
    states = [observation_index(d0, n, levels)]
    obs = []
    for a in actions:
        q = qs[class_of(a, qs)]
        i1, i2 = divmod(states[-1], levels)
        i1 = min(levels - 1, i1 + int(rng.random() < q)) if i1 < levels - 1 else i1
        i2 = min(levels - 1, i2 + int(rng.random() < q)) if i2 < levels - 1 else i2
        states.append(levels * i1 + i2)
        if Cm is not None:
            obs.append(int(rng.choice(n, p=Cm[:, states[-1]])))
    return np.array(states), (np.array(obs, dtype=int) if Cm is not None else None)
