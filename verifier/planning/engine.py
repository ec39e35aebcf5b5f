"""The monitor's engine: one Storm call per estimate, the rest in numpy.

A *solution* at an estimate q is Storm's sound minimum expected cost at every state (one call) and
the greedy policy of its values on the affine model (twinguard.verifier.planning.affine). What is flown is
never taken on trust from it: a policy's safety and cost are evaluated on its own chain from the
current state at the current estimate (twinguard.verifier.planning.policy_values), and its gap to the optimum is
``(its cost's upper bound - the optimum's lower bound) / the optimum's lower bound``.

``assess`` is what a step needs before it flies a policy (a few milliseconds); ``solve`` and
``safest`` are the Storm calls (tens of milliseconds at the paper's scale, seconds at 10^6 states).
``prefetch`` has a helper process (twinguard.verifier.core.processes.Helpers, a fork of this one) compute a solve's
Storm values ahead of time, on another core; ``solve`` then takes them from there -- the same
values, by the same code on the same inputs.
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order

from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.processes import Helpers, can_fork_helpers
from twinguard.verifier.core.tolerances import NEAR_ONE

from .affine import AffineModel
from .checker import complement, probability
from .policy_values import Evaluation, Policy, evaluate, greedy

HELPERS = 2  # helper processes per engine: a solve ahead on each of two cores


def _key(q: dict[str, float], state: int) -> tuple:
    return tuple(sorted((k, float(v)) for k, v in q.items())), int(state)


@dataclass
class Solution:
    """The min-cost solution at one estimate, seen from one state."""

    q: dict
    state: int
    policy: Policy
    optimum: Bounds  # Storm's sound bounds of the minimum expected cost at ``state``
    seconds: float


def gap(cost: Bounds, optimum: Bounds) -> float:
    """The certified relative gap of a policy's cost to the optimum (inf when the optimum is 0)."""
    if optimum.lower <= 0.0:
        return 0.0 if cost.upper <= 0.0 else float("inf")
    return max(0.0, (cost.upper - optimum.lower) / optimum.lower)


class Engine:
    """The affine model of a built parametric MDP with its checker (labels, reward, precision)."""

    def __init__(self, built, checker, *, stopping: bool):
        self.built, self.checker, self.stopping = built, checker, stopping
        self.am = AffineModel.of(built, checker.spec)
        self._graph: sp.csr_matrix | None = None
        self._helpers: Helpers | None = None
        self.helper_count = HELPERS  # 0: no helpers (every solve here)
        self.helped = 0  # solves whose Storm values a helper computed

    def ahead(self, state: int) -> np.ndarray | None:
        """bool[states]: the states some scheduler can still reach from ``state`` that are not
        done -- the only ones whose values a plan from ``state`` ever uses. Storm solves only those
        (its successors never leave them); None when the model does not stop (end components could
        hide among them), and then Storm solves every state."""
        if not self.stopping:
            return None
        if self._graph is None:
            am = self.am
            owner = am.state_of[np.repeat(np.arange(len(am.indptr) - 1), np.diff(am.indptr))]
            # float64 already: the search would convert (copy) any other type at every call
            self._graph = sp.csr_matrix(
                (np.ones(len(am.indices)), (owner, am.indices)), shape=(am.n_states, am.n_states)
            )
            self._graph.sum_duplicates()
        mask = np.zeros(self.am.n_states, dtype=bool)
        mask[breadth_first_order(self._graph, int(state), directed=True, return_predecessors=False)] = True
        return mask & ~self.am.done

    def _hint(self, ahead: np.ndarray | None, fixed: np.ndarray | None = None):
        """Storm's hint to solve only the states ``ahead`` (None: every state); the last two are
        kept, since the states ahead change only when something irreversible happens (a panel's
        damage, a delivery)."""
        if ahead is None:
            return None
        key = (ahead.tobytes(), None if fixed is None else fixed.tobytes())
        cache = self.__dict__.setdefault("_hints", {})
        if key not in cache:
            if len(cache) >= 2:
                cache.pop(next(iter(cache)))
            cache[key] = storm.only_these_states(ahead, fixed)
        return cache[key]

    def solve(self, q: dict[str, float], state: int, ahead: np.ndarray | None = None) -> Solution:
        """Storm's minimum expected cost at q on the states ahead of ``state`` (sound bounds at
        ``state``), and the greedy policy of its values (meaningful on those states); ``ahead``:
        :meth:`ahead` of ``state`` when the caller has it. Storm's values come from a helper when
        :meth:`prefetch` asked one for them (the same values), otherwise from a call here."""
        t0 = time.perf_counter()
        ahead = self.ahead(state) if ahead is None else ahead
        got = self._helpers.take(_key(q, state)) if self._helpers is not None else None
        self.helped += got is not None
        v, optimum = got if got is not None else self._min_cost_values(q, state, ahead)
        rows = greedy(self.am, self.am.matrix(q), self.am.costs(q), v)
        return Solution(
            q=dict(q), state=state, policy=self._policy(rows, ahead), optimum=optimum, seconds=time.perf_counter() - t0
        )

    def prefetch(self, q: dict[str, float], state: int) -> bool:
        """Have a helper process compute Storm's values for ``solve(q, state)`` now, on another
        core, while this process goes on (the monitor asks for the estimate its mission reaches
        if the manoeuvre just decided does no damage); False where no helper can take it (one core,
        a threaded process, all busy). Never needed for a result: only for its time."""
        if self._helpers is None:
            if self.helper_count <= 0 or not can_fork_helpers():
                return False
            self._helpers = Helpers(self._helper_values, self.helper_count)
            weakref.finalize(self, self._helpers.close)
        return self._helpers.submit(_key(q, state), dict(q), int(state))

    def helper_cpu_seconds(self) -> float:
        """The CPU time this engine's helper processes have used so far."""
        return 0.0 if self._helpers is None else self._helpers.cpu_seconds()

    def _helper_values(self, q: dict[str, float], state: int) -> tuple[np.ndarray, Bounds]:
        """What a helper computes for :meth:`prefetch` (in the helper, on its copy of the model);
        Storm's log stays off the parent's stdout."""
        with storm.storm_log():
            return self._min_cost_values(q, state, self.ahead(state))

    def _min_cost_values(self, q: dict[str, float], state: int, ahead: np.ndarray | None) -> tuple[np.ndarray, Bounds]:
        mdp = self.built.instantiate(q, valuations=False)
        return storm.value_vectors(
            mdp,
            self.checker.properties["min_cost"],
            self.checker.env,
            at=state,
            hint=self._hint(ahead),
            what="checking the minimum expected cost at every state ahead",
        )

    def _policy(self, rows: np.ndarray, only: np.ndarray | None) -> Policy:
        """The policy of these rows on the states ``only``; the last one again when it was planned
        for all of them with the same rows there (its graph and topological order are then not built
        twice -- the min-cost policy changes rarely, and the states ahead only shrink)."""
        last = getattr(self, "_last", None)
        if last is not None:
            if only is None:
                same = last.only is None and np.array_equal(last.rows, rows)
            else:
                same = (last.only is None or bool(np.all(last.only[only]))) and np.array_equal(
                    last.rows[only], rows[only]
                )
            if same:
                return last
        self._last = Policy(self.am, rows, only)
        return self._last

    def assess(self, policy: Policy, state: int, q: dict[str, float]) -> Evaluation:
        """The policy's safety and expected cost from ``state`` at q (its own chain)."""
        return evaluate(self.am, policy.chain(state), q)

    def safest(self, q: dict[str, float], state: int, ahead: np.ndarray | None = None) -> tuple[Policy, Bounds]:
        """The policy of the best achievable safety at q, and that best safety at ``state``."""
        mdp = self.built.instantiate(q, valuations=False)
        M = self.am.matrix(q)
        zeros = np.zeros(M.shape[0])
        ahead = self.ahead(state) if ahead is None else ahead
        if self.stopping:  # 1 - P[!goal U (crash & !goal)]: precise near 1 (see checker)
            u, b = storm.value_vectors(
                mdp,
                self.checker.properties["min_unsafe"],
                self.checker.env,
                at=state,
                hint=self._hint(ahead, self.am.crash & ~self.am.goal),
                what="checking the best achievable safety at every state ahead",
            )
            rows = greedy(self.am, M, zeros, u)
            best = complement(b)
            if (
                best.upper >= 1.0
                and best.value >= 1.0 - NEAR_ONE
                and storm.holds(
                    storm.with_initial_state(mdp, state),
                    self.checker.properties["surely_safe"],
                    what="checking safety = 1",
                )
            ):
                best = Bounds.exact(1.0)  # proven on the graph, as the checker does
        else:
            v, b = storm.value_vectors(
                mdp,
                self.checker.properties["max_safety"],
                self.checker.env,
                at=state,
                what="checking the best achievable safety at every state",
            )
            rows = greedy(self.am, M, zeros, -v)
            best = probability(b)
        return Policy(self.am, rows, ahead), best
