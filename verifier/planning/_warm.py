"""The engine's certified solves without Storm: the arrays of the states ahead, the instantiation
at an estimate and the values of the policies evaluated there, kept while they are used
(twinguard.verifier.planning.policy_iteration computes; this module only remembers).

Everything kept is a pure function of its key (the states ahead, the estimate, the policy), so
keeping it changes no number: a policy flown at a step is evaluated once, and the solve that
follows starts from that evaluation.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
import scipy.sparse as sp

from ._ahead import Ahead
from ._bellman import certify_optimum
from .affine import AffineModel
from .policy_iteration import COLUMNS, MAX_ROUNDS, Optimum, PolicyValues, evaluate, improved, iterate, local_rows


def _point_key(q: dict[str, float]) -> tuple:
    return tuple(sorted((k, float(v)) for k, v in q.items()))


class _Kept(OrderedDict):
    """The last ``size`` entries, the oldest dropped first."""

    def __init__(self, size: int):
        super().__init__()
        self.size = size

    def keep(self, key, value):
        self[key] = value
        self.move_to_end(key)
        while len(self) > self.size:
            self.popitem(last=False)
        return value


class Warm:
    """The certified solves' state for one affine model."""

    def __init__(self, am: AffineModel):
        self.am = am
        self._aheads = _Kept(2)
        self._points = _Kept(2)
        self._values = _Kept(4)  # the policy flown, the one solved, the safest, one more
        # a new policy's chain keeps the last one's topological order where it still holds (the
        # engine's warm decisions; the same bounds, the values possibly other in the last bits)
        self.reuse_order = False

    def ahead(self, mask: np.ndarray) -> Ahead:
        last = getattr(self, "_last", None)
        if last is not None and last[0] is mask:  # the engine hands the same array while it holds
            return last[1]
        key = mask.tobytes()
        got = self._aheads.get(key)
        if got is None:
            got = self._aheads.keep(key, Ahead(self.am, mask))
        self._last = (mask, got)
        return got

    def point(self, ahead: Ahead, q: dict[str, float]) -> tuple[sp.csr_matrix, tuple[np.ndarray, np.ndarray]]:
        """The rows ahead instantiated at q and their rewards (cost, unsafe)."""
        key = (ahead.key, _point_key(q))
        got = self._points.get(key)
        if got is None:
            qv = ahead.point(q)
            got = self._points.keep(key, (ahead.matrix(qv), (ahead.reward(qv, "cost"), ahead.reward(qv, "unsafe"))))
        return got

    def values(self, ahead: Ahead, q: dict[str, float], sel: np.ndarray) -> PolicyValues | None:
        """The values of the local policy ``sel`` at q with their error bounds (None: unsolvable)."""
        key = (ahead.key, _point_key(q), sel.tobytes())
        if key in self._values:
            return self._values[key]
        P, rewards = self.point(ahead, q)
        return self._values.keep(key, evaluate(ahead, P, rewards, sel, self.reuse_order))

    def values_of_rows(self, ahead: Ahead, q: dict[str, float], rows: np.ndarray) -> PolicyValues | None:
        """The same for a policy given as a global row per state."""
        return self.values(ahead, q, local_rows(ahead, rows))

    def optimum(
        self, ahead: Ahead, q: dict[str, float], kind: str, start_rows: np.ndarray, rounds: int = MAX_ROUNDS
    ) -> Optimum | None:
        """Certified policy iteration for ``kind`` from the global policy ``start_rows``, at most
        ``rounds`` evaluations."""
        P, rewards = self.point(ahead, q)
        return iterate(
            ahead,
            P,
            rewards,
            kind,
            local_rows(ahead, start_rows),
            evaluated=lambda sel: self.values(ahead, q, sel),
            rounds=rounds,
        )

    def refined(
        self, ahead: Ahead, q: dict[str, float], kind: str, start_rows: np.ndarray, tie: float, rounds: int = MAX_ROUNDS
    ) -> Optimum | None:
        """Policy iteration for ``kind`` from the global policy ``start_rows`` whose improvement
        step uses the tolerance ``tie`` instead of POLICY_TIE, and the certificate of its last
        policy (the same as :meth:`optimum`'s); None where it gives none (a cycle among tied
        policies included). A smaller ``tie`` leaves less improvement to the certificate's lower
        bound, so the optimum's bounds come out tighter (Engine.tied)."""
        P, rewards = self.point(ahead, q)
        j = COLUMNS[kind]
        sel = local_rows(ahead, start_rows)
        seen: set[bytes] = set()
        for done in range(1, rounds + 1):
            pv = self.values(ahead, q, sel)
            if pv is None:
                return None
            Q = rewards[j] + P @ pv.x[j]
            new = improved(ahead, Q, sel, tie)
            if new is sel:
                lower = certify_optimum(ahead, P, pv, j, Q)
                return None if lower is None else Optimum(values=pv, lower=lower, rounds=done, kind=kind)
            seen.add(sel.tobytes())
            if new.tobytes() in seen:
                return None
            sel = new
        return None
