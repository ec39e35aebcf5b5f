"""The damage dynamics of the digital twin's network: the state's indexing and each manoeuvre
class's transition matrix.

State: a pair of damage levels (i1, i2) in {0..levels-1}^2 (levels = 9: theta = 0.0 .. 0.8),
flattened as d = levels * i1 + i2.  Class u advances each panel independently by one level with
probability q_u per step (the last level is absorbing), so T_u = kron(P1(q_u), P1(q_u)); a
state-dependent class has one probability per level below failure (:func:`level_transition`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from twinguard.verifier.core.errors import UsageError

from ._checks import check_levels, check_q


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


def transitions(qs: dict[str, float], levels: int) -> dict[str, np.ndarray]:
    """Every class's transition matrix T_u, in the order of ``qs``."""
    return {u: transition(q, levels) for u, q in qs.items()}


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
