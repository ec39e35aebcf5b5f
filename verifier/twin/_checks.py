"""Argument checks shared by the twin's modules: every bad input becomes a UsageError that says what
was expected. Nothing here computes anything beyond the check itself."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.options import check_probability


def is_real(value) -> bool:
    """A real number (Python or numpy), but not a bool."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def state_index(i1: int, i2: int, levels: int = 9) -> int:
    """Flat index d = levels * i1 + i2 of the level pair (i1, i2)."""
    if not (0 <= i1 < levels and 0 <= i2 < levels):
        raise UsageError(f"damage levels ({i1}, {i2}) outside 0..{levels - 1}")
    return int(levels * i1 + i2)


def check_levels(levels) -> int:
    if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)) or levels < 2:
        raise UsageError(f"levels must be an integer >= 2, got {levels!r}")
    return int(levels)


def check_q(q, name="q") -> float:
    try:
        value = float(q)
    except (TypeError, ValueError):
        raise UsageError(f"{name} must be a probability, got {q!r}") from None
    return check_probability(value, name)


def check_qs(qs) -> dict[str, float]:
    """The mapping manoeuvre class -> q, with every q a probability (order kept)."""
    if not isinstance(qs, Mapping) or not qs:
        raise UsageError(
            f"qs must be a non-empty mapping manoeuvre class -> q, got {type(qs).__name__}",
            hint='e.g. {"gentle": 0.02, "aggressive": 0.1}',
        )
    return {str(k): check_q(v, f"q of class {k!r}") for k, v in qs.items()}


def check_horizon(horizon) -> int:
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 0:
        raise UsageError(f"horizon must be a non-negative integer, got {horizon!r}")
    return int(horizon)


def levels_of_size(n: int, what: str) -> int:
    """The number of levels per panel of a two-panel state space with n states."""
    levels = math.isqrt(n)
    if levels * levels != n or levels < 2:
        raise UsageError(f"{what} has {n} states, which is not levels^2 for a two-panel state")
    return levels


def check_distribution(p, what: str, n: int | None = None) -> np.ndarray:
    arr = np.asarray(p, dtype=float)
    if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
        raise UsageError(f"{what} must be a vector of {n if n else 'levels^2'} probabilities, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0) or abs(arr.sum() - 1.0) > 1e-8:
        raise UsageError(f"{what} must be non-negative and sum to 1 (sum is {arr.sum():.12g})")
    return arr


def check_likelihood(C, n: int) -> np.ndarray:
    """C[o, d] = p(O = o | D = d): (n, n), finite, non-negative, every column summing to one."""
    arr = np.asarray(C, dtype=float)
    if arr.shape != (n, n):
        raise UsageError(
            f"the likelihood C[o, d] must have shape ({n}, {n}), got {arr.shape}",
            hint="use Confusion.likelihood() from twinguard.verifier.twin.confusion",
        )
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise UsageError("the likelihood C[o, d] must be finite and non-negative")
    sums = arr.sum(axis=0)
    if np.max(np.abs(sums - 1.0)) > 1e-8:
        raise UsageError(
            "every column C[:, d] of the likelihood must sum to 1 over observations o "
            f"(worst column sums to {sums[np.argmax(np.abs(sums - 1))]:.12g})",
            hint="C[o, d] = p(O = o | D = d); pass the transpose of a row-normalised confusion matrix",
        )
    return arr


def observation_index(o, n: int, levels: int) -> int:
    """A state or observation given as a flat index or a level pair, as a flat index."""
    if isinstance(o, (int, np.integer)) and not isinstance(o, bool):
        if not 0 <= o < n:
            raise UsageError(f"observation index {o} outside 0..{n - 1}")
        return int(o)
    try:
        i1, i2 = (int(v) for v in o)
    except (TypeError, ValueError):
        raise UsageError(f"an observation is a state index 0..{n - 1} or a level pair (i1, i2), got {o!r}") from None
    return state_index(i1, i2, levels)


def class_of(action, qs: Mapping[str, float]) -> str:
    """The manoeuvre class named by ``action`` (its name, or its position in ``qs``)."""
    if isinstance(action, (str, np.str_)) and str(action) in qs:
        return str(action)
    if isinstance(action, (int, np.integer)) and not isinstance(action, bool) and 0 <= action < len(qs):
        return list(qs)[int(action)]
    raise UsageError(
        f"unknown manoeuvre class {action!r}", hint=f"use one of {', '.join(map(repr, qs))} (or its position)"
    )
