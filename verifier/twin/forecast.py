"""The network's prediction of the damage state under a policy: p_{t+1}(d') = sum_d sum_u p_t(d)
pi_t(u | d) T_u(d, d') (:func:`predict`, a :class:`Prediction` of the marginals and their summaries
per panel), and the policies it accepts (:func:`policy_arrays`). The mission's prediction under the
min-cost policy, with Storm, is :mod:`.prediction`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeAlias

import numpy as np
from numpy.typing import ArrayLike

from twinguard.verifier.core.errors import UsageError

from ._checks import check_distribution, check_horizon, check_qs, class_of, levels_of_size
from .dynamics import level_transition, transitions

PolicyLike: TypeAlias = Any  # what policy_arrays accepts (its docstring): arrays, mappings or sequences of them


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
    per_class = transitions(qs, levels)
    for u, r in (rates or {}).items():
        per_class[class_of(u, qs)] = level_transition(r, levels)
    stacked = np.stack(list(per_class.values())).reshape(k * n, n)
    out = np.empty((horizon + 1, n))
    out[0] = p
    for t in range(horizon):
        p = (pis[t] * p[None, :]).reshape(k * n) @ stacked
        out[t + 1] = p
    return Prediction(out, levels, level_step)
