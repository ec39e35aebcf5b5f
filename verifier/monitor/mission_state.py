"""Where a mission stands between two steps, and the seeded random streams of its steps: step t
draws its randomness from ``SeedSequence([seed, t, stream])``, so that nothing but the log is
needed to continue a mission."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .learning import Learner

SIM, DECIDE, SENSE, PILOT = 0, 1, 2, 3  # the independent random streams of a step


def rng_for(seed: int | None, t: int, stream: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed or 0), t, stream]))


@dataclass
class MissionState:
    """Where the mission stands: the plan's state, the physical asset's, what has been learnt."""

    posteriors: dict
    learner: Learner
    s: int
    s_phys: int
    t: int = 0
    cumulative: float = 0.0
    decision: str | None = None
    first: dict | None = None
    last: dict | None = None
    alerts: int = 0
    steps: list = field(default_factory=list)
    observations: list = field(default_factory=list)
    last_hash: str = ""  # the hash of the log's last record (on resume)
