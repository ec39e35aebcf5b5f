"""The digital twin's dynamic network in numpy: damage dynamics, the forward filter, the expected
Bernoulli counts of one step, and the prediction of the damage state under a policy.

State: a pair of damage levels (i1, i2) in {0..levels-1}^2 (levels = 9: theta = 0.0 .. 0.8),
flattened as d = levels * i1 + i2.  Per slice the paper's network (section 2) has the digital state
D_t, the observation O_t (the estimator's output, with likelihood C[o, d] = p(O_t = o | D_t = d)) and
the manoeuvre U_t; edges D_t -> O_t, D_{t-1} -> D_t, U_{t-1} -> D_t and, for prediction,
D_t -> U_t through the policy pi_t(u | d).

Manoeuvre classes are named (e.g. {"gentle": q_gen, "aggressive": q_agg}); class u advances each
panel independently by one level with probability q_u per step (the last level is absorbing), so
T_u = kron(P1(q_u), P1(q_u)).  Arrays indexed by class follow the order of the ``qs`` mapping.

This is the production path; :mod:`.pgmpy_network` computes the same filter and prediction by exact
variable elimination on the unrolled network, as a slow reference.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, NamedTuple, TypeAlias

import numpy as np
from numpy.typing import ArrayLike

from twinguard.verifier.core.errors import UsageError

from ._checks import (
    check_distribution,
    check_horizon,
    check_levels,
    check_likelihood,
    check_q,
    check_qs,
    class_of,
    levels_of_size,
    observation_index,
    state_index,
)

ActionClass: TypeAlias = "str | int"  # a manoeuvre class: its name, or its position in qs
StateLike: TypeAlias = "int | Iterable[int]"  # a state or observation: a flat index or a level pair (i1, i2)
PolicyLike: TypeAlias = Any  # what policy_arrays accepts (its docstring): arrays, mappings or sequences of them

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


# ---- state indexing and damage dynamics ---------------------------------------------------------
def state_levels(d: int, levels: int = 9) -> tuple[int, int]:
    """The level pair (i1, i2) of the flat index d."""
    if not 0 <= d < levels * levels:
        raise UsageError(f"state index {d} outside 0..{levels * levels - 1}")
    return divmod(int(d), levels)


def panel_matrix(q: float, levels: int = 9) -> np.ndarray:
    """One panel's (levels x levels) transition matrix: stay 1 - q, advance q, last level absorbing."""
    levels = check_levels(levels)
    q = check_q(q)
    p = np.zeros((levels, levels))
    idx = np.arange(levels - 1)
    p[idx, idx] = 1.0 - q
    p[idx, idx + 1] = q
    p[-1, -1] = 1.0
    return p


def transition(q: float, levels: int = 9) -> np.ndarray:
    """Two independent panels: T = kron(P1, P1), T[d, d'] with d = levels * i1 + i2."""
    p = panel_matrix(q, levels)
    return np.kron(p, p)


def _transitions(qs: dict[str, float], levels: int) -> dict[str, np.ndarray]:
    return {u: transition(q, levels) for u, q in qs.items()}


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
        self._T = _transitions(self.qs, self.levels)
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
        self._T = _transitions(self.qs, self.levels)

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


def level_transition(rates: ArrayLike, levels: int) -> np.ndarray:
    """Two independent panels whose advance probability depends on the level: ``rates[z]`` at z."""
    rates = np.asarray(rates, dtype=float)
    if rates.shape != (levels - 1,):
        raise UsageError(f"need one rate per level below failure ({levels - 1}), got {rates.shape}")
    for z, q in enumerate(rates):
        check_q(q, f"the rate at level {z}")
    p = np.zeros((levels, levels))
    idx = np.arange(levels - 1)
    p[idx, idx] = 1.0 - rates
    p[idx, idx + 1] = rates
    p[-1, -1] = 1.0
    return np.kron(p, p)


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


# ---- prediction ---------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Prediction:
    """Predicted marginals p(D_t), t = 0..horizon, and summaries per panel."""

    marginals: np.ndarray  # (horizon + 1, levels^2)
    levels: int
    level_step: float = 0.1

    @property
    def horizon(self) -> int:
        return self.marginals.shape[0] - 1

    @property
    def grids(self) -> np.ndarray:
        """(horizon + 1, levels, levels): [t, i1, i2]."""
        return self.marginals.reshape(-1, self.levels, self.levels)

    @property
    def panel_marginals(self) -> np.ndarray:
        """(horizon + 1, 2, levels): p(panel i at level k) over time."""
        g = self.grids
        return np.stack([g.sum(axis=2), g.sum(axis=1)], axis=1)

    @property
    def expected_level(self) -> np.ndarray:
        """(horizon + 1, 2) expected damage level per panel."""
        return self.panel_marginals @ np.arange(self.levels, dtype=float)

    @property
    def expected_damage(self) -> np.ndarray:
        """(horizon + 1, 2) expected stiffness loss theta per panel (level * level_step)."""
        return self.expected_level * self.level_step

    @property
    def failure_probability(self) -> np.ndarray:
        """(horizon + 1,) p(some panel at the last (failure) level)."""
        g = self.grids
        return g[:, -1, :].sum(axis=1) + g[:, :-1, -1].sum(axis=1)


def _policy_step(p: PolicyLike, classes: list[str], n: int, where: str) -> np.ndarray:
    """One stationary policy (a mapping class -> (n,) array or an (n_classes, n) array), checked."""
    k = len(classes)
    if isinstance(p, Mapping):
        unknown = sorted(set(map(str, p)) - set(classes))
        if unknown:
            raise UsageError(f"policy{where} names unknown manoeuvre classes {unknown}", hint=f"classes are {classes}")
        arr = np.array([np.broadcast_to(np.asarray(p.get(u, 0.0), dtype=float), (n,)) for u in classes])
    else:
        arr = np.asarray(p, dtype=float)
    if arr.shape != (k, n):
        raise UsageError(
            f"policy{where} must have shape (n_classes={k}, {n}), got {arr.shape}",
            hint="pi[u, d] = p(U = u | D = d), classes in the order of qs",
        )
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise UsageError(f"policy{where} has negative or non-finite probabilities")
    sums = arr.sum(axis=0)
    if np.max(np.abs(sums - 1.0)) > 1e-8:
        raise UsageError(
            f"policy{where}: pi(. | d) must sum to 1 over classes for every d "
            f"(state {int(np.argmax(np.abs(sums - 1)))} sums to "
            f"{sums[np.argmax(np.abs(sums - 1))]:.12g})"
        )
    return arr


def policy_arrays(policy: PolicyLike, qs: Mapping[str, float], n: int, horizon: int) -> list[np.ndarray]:
    """Normalise a policy into ``horizon`` arrays pi_t of shape (n_classes, n), pi_t[u, d] = pi_t(u | d).

    Accepted: a mapping class -> (n,) array, an (n_classes, n) array (both stationary), an
    (H, n_classes, n) array or a sequence of the stationary forms (time-varying, H >= horizon; the
    first ``horizon`` are used).
    """
    classes = list(qs)
    if isinstance(policy, Mapping):
        return [_policy_step(policy, classes, n, "")] * horizon
    if isinstance(policy, np.ndarray) and policy.ndim == 2:
        return [_policy_step(policy, classes, n, "")] * horizon
    if isinstance(policy, np.ndarray) and policy.ndim == 3:
        steps = list(policy)
    elif isinstance(policy, (list, tuple)):
        try:
            arr = np.asarray(policy, dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is not None and arr.ndim == 2:
            return [_policy_step(arr, classes, n, "")] * horizon
        steps = list(policy)
    else:
        raise UsageError(
            f"unsupported policy type {type(policy).__name__}",
            hint="give an (n_classes, n) array, a mapping class -> (n,) array, or a sequence of those (one per step)",
        )
    if len(steps) < horizon:
        raise UsageError(
            f"the time-varying policy has {len(steps)} steps but the horizon is {horizon}",
            hint="give one pi_t per prediction step",
        )
    return [_policy_step(p, classes, n, f" at step {t}") for t, p in enumerate(steps[:horizon])]


def predict(
    p0: ArrayLike,
    qs: Mapping[str, float],
    policy: PolicyLike,
    horizon: int,
    *,
    level_step: float = 0.1,
    rates: Mapping[str, Sequence[float]] | None = None,
) -> Prediction:
    """p_{t+1}(d') = sum_d sum_u p_t(d) pi_t(u | d) T_u(d, d'), t = 0..horizon-1. ``rates`` gives a
    state-dependent class its probability per level below failure (it replaces the class's q)."""
    p0 = np.asarray(p0, dtype=float)
    levels = levels_of_size(p0.size, "p0")
    n = p0.size
    p = check_distribution(p0, "p0", n)
    qs = check_qs(qs)
    horizon = check_horizon(horizon)
    pis = policy_arrays(policy, qs, n, horizon)
    k = len(qs)
    # stacked[u * n + d, d'] = T_u[d, d'], so one product sums over both d and u
    per_class = _transitions(qs, levels)
    for u, r in (rates or {}).items():
        per_class[class_of(u, qs)] = level_transition(r, levels)
    stacked = np.stack(list(per_class.values())).reshape(k * n, n)
    out = np.empty((horizon + 1, n))
    out[0] = p
    for t in range(horizon):
        p = (pis[t] * p[None, :]).reshape(k * n) @ stacked
        out[t + 1] = p
    return Prediction(out, levels, level_step)
