"""The monitor's engine: the optimum at each estimate, the rest in numpy.

A *solution* at an estimate q is the minimum expected cost at the states ahead of the current one
with sound bounds, and a policy that attains it. On a model where every scheduler ends (stopping)
it is computed without Storm, by certified policy iteration warm-started from the previous
estimate's solution (twinguard.verifier.planning.policy_iteration: the policy's values by an exact
chain solve with rigorous error bounds, optimality by a lower bound L <= T(L) checked with the
rounding counted). A mission's first solve starts from Storm's sound values, and Storm's solution
(its sound minimum cost at every state, one call, and the greedy policy of its values on the
affine model, twinguard.verifier.planning.affine) remains wherever the certificate fails, and on
models that do not stop. What is flown is never taken on trust from a solution: a policy's safety
and cost are evaluated at the current estimate with sound bounds on all the states ahead (or on
its own chain from the current state), and its gap to the optimum is ``(its cost's upper bound -
the optimum's lower bound) / the optimum's lower bound``.

``assess`` is what a step needs before it flies a policy (a few milliseconds); ``solve`` and
``safest`` find the optimum. ``prefetch`` has a helper process (twinguard.verifier.core.processes.Helpers,
a fork of this one) compute a Storm solve's values ahead of time, on another core; ``solve`` then
takes them from there -- the same values, by the same code on the same inputs. Certified solves
need no helpers.
"""

from __future__ import annotations

import math
import time
import weakref
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components

from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.processes import Helpers, can_fork_helpers
from twinguard.verifier.core.tolerances import NEAR_ONE, POLICY_TIE, POLICY_TIE_REFINED, at_most

from ._warm import Warm
from .affine import AffineModel
from .checker import complement, probability
from .policy_iteration import Optimum, PolicyValues
from .policy_values import Evaluation, Policy, evaluate, greedy

HELPERS = 2  # helper processes per engine: a solve ahead on each of two cores
# the certified solves' defaults (Engine.set_warm): a new policy's chain ordered as the last one
# where that still orders it; a mission's first safest solve from the min-cost policy (False: from
# Storm's values). On the paper mission (seed 7) both decide the same manoeuvre at every step; at
# t = 5 the warm start ends in another policy of the same certified safety that costs less (1981.2
# against 2003.5), so the flown policy's gap is within `gap` and t = 6 takes the fast path.
REUSE_ORDER = True
WARM_SAFEST = True


def _key(q: dict[str, float], state: int) -> tuple:
    return tuple(sorted((k, float(v)) for k, v in q.items())), int(state)


@dataclass
class Solution:
    """The min-cost solution at one estimate, seen from one state."""

    q: dict
    state: int
    policy: Policy
    optimum: Bounds  # sound bounds of the minimum expected cost at ``state``
    seconds: float
    certified: bool = False  # by certified policy iteration (else Storm's values and their greedy policy)
    rounds: int = 0  # its policy evaluations
    # the last safest policy of the mission up to this solution (the next safest solve starts there)
    safest_rows: np.ndarray | None = None
    values: PolicyValues | None = None  # the certified policy's values on the states ahead

    def covers(self, ahead: np.ndarray | None) -> bool:
        """Was this solution's policy planned on all of the states ``ahead``?"""
        only = self.policy.only
        return ahead is not None and only is not None and bool(np.all(only[ahead]))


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
        self._components: np.ndarray | None = None
        self._ahead_of: tuple[int, np.ndarray] | None = None
        self._helpers: Helpers | None = None
        self.helper_count = HELPERS  # 0: no helpers (every solve here)
        self.helped = 0  # solves whose Storm values a helper computed
        # certified policy iteration on a stopping model (False: Storm's values at every estimate);
        # its arrays (_ahead.py) are the affine ones, so a model with polynomial entries (products
        # of parameters, issue 25) is solved by Storm at every estimate and assessed on its chains
        self.certifying = stopping and not self.am.has_polynomials
        self.warm = Warm(self.am)
        self.warm_safest = WARM_SAFEST
        self.set_warm(REUSE_ORDER, WARM_SAFEST)
        # solves by route (certified or Storm's), policy evaluations
        self.stats = {"certified": 0, "storm": 0, "rounds": 0, "safest_certified": 0, "safest_storm": 0}

    def set_warm(self, reuse_order: bool, safest: bool) -> None:
        """How the certified solves start (defaults :data:`REUSE_ORDER`, :data:`WARM_SAFEST`).
        ``reuse_order``: a policy's chain keeps the previous chain's topological order where it
        still orders it (no search for strong components; the values may differ in the last bits,
        inside their bounds). ``safest``: a mission's first safest solve starts from the min-cost
        solution's policy (no Storm call unless its certificate fails), else from Storm's values;
        the two may end in different policies among those tied in safety. Both are certified the
        same way. The certified solves' kept values are dropped (computed the other way)."""
        self.warm_safest = bool(safest)
        self.warm = Warm(self.am)
        self.warm.reuse_order = bool(reuse_order)

    def ahead(self, state: int) -> np.ndarray | None:
        """bool[states]: the states some scheduler can still reach from ``state`` that are not
        done -- the only ones whose values a plan from ``state`` ever uses. Storm solves only those
        (its successors never leave them); None when the model does not stop (end components could
        hide among them), and then Storm solves every state."""
        if not self.stopping:
            return None
        if self._graph is not None and self._components is not None and self._ahead_of is not None:
            label, mask = self._ahead_of
            if self._components[state] == label:  # the same strong component: the same states ahead
                return mask
        if self._graph is None:
            am = self.am
            owner = am.state_of[np.repeat(np.arange(len(am.indptr) - 1), np.diff(am.indptr))]
            # float64 already: the search would convert (copy) any other type at every call
            self._graph = sp.csr_matrix(
                (np.ones(len(am.indices)), (owner, am.indices)), shape=(am.n_states, am.n_states)
            )
            self._graph.sum_duplicates()
            self._components = connected_components(self._graph, directed=True, connection="strong")[1]
        mask = np.zeros(self.am.n_states, dtype=bool)
        mask[breadth_first_order(self._graph, int(state), directed=True, return_predecessors=False)] = True
        mask &= ~self.am.done
        assert self._components is not None  # made with the graph
        self._ahead_of = (int(self._components[state]), mask)
        return mask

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

    def solve(
        self, q: dict[str, float], state: int, ahead: np.ndarray | None = None, start: Solution | None = None
    ) -> Solution:
        """The minimum expected cost at q on the states ahead of ``state`` (sound bounds at
        ``state``) and a policy attaining it (meaningful on those states); ``ahead``: :meth:`ahead`
        of ``state`` when the caller has it. On a stopping model by certified policy iteration from
        the policy of ``start`` (the previous estimate's solution: its values at q are those the
        fast path computed to fly it), or without one from the greedy policy of Storm's values.
        Where no certificate passes (or the model does not stop), Storm's values and their greedy
        policy; they come from a helper when :meth:`prefetch` asked one for them (the same
        values), otherwise from a call here."""
        t0 = time.perf_counter()
        ahead = self.ahead(state) if ahead is None else ahead
        if self.certifying and ahead is not None:
            found = self._certified_solve(q, state, ahead, start)
            if found is not None:
                opt, rows = found
                cost = opt.values.cost_at(state)
                lower = min(opt.lower_at(state), cost.lower)
                self.stats["certified"] += 1
                self.stats["rounds"] += opt.rounds
                return Solution(
                    q=dict(q),
                    state=state,
                    policy=self._policy(rows, ahead),
                    optimum=Bounds(min(max(cost.value, lower), cost.upper), lower, cost.upper),
                    seconds=time.perf_counter() - t0,
                    certified=True,
                    rounds=opt.rounds,
                    safest_rows=start.safest_rows if start is not None and start.covers(ahead) else None,
                    values=opt.values,
                )
        got = self._helpers.take(_key(q, state)) if self._helpers is not None else None
        self.helped += got is not None
        v, optimum = got if got is not None else self._min_cost_values(q, state, ahead)
        rows = greedy(self.am, self.am.matrix(q), self.am.costs(q), v)
        self.stats["storm"] += 1
        return Solution(
            q=dict(q), state=state, policy=self._policy(rows, ahead), optimum=optimum, seconds=time.perf_counter() - t0
        )

    def _certified_solve(
        self, q: dict[str, float], state: int, ahead: np.ndarray, start: Solution | None
    ) -> tuple[Optimum, np.ndarray] | None:
        """Certified policy iteration from ``start``'s policy, else from the greedy policy of
        Storm's values: (the optimum, its policy as a global row per state), or None."""
        A = self.warm.ahead(ahead)
        opt = None
        if start is not None and start.covers(ahead):
            base = start.policy.rows
            opt = self.warm.optimum(A, q, "cost", base)
        if opt is None:
            v, _ = self._min_cost_values(q, state, ahead)
            base = greedy(self.am, self.am.matrix(q), self.am.costs(q), v)
            opt = self.warm.optimum(A, q, "cost", base)
        if opt is None:
            return None
        rows = np.array(base, dtype=np.int64, copy=True)
        rows[A.states] = A.rows[opt.values.sel]
        return opt, rows

    def tied(self, q: dict[str, float], state: int, choices: list[int], kind: str = "cost") -> bool:
        """Is each of these choices (global rows of ``state``) certified optimal at q within the tie
        tolerance :data:`POLICY_TIE` (relatively and absolutely, ``tolerances.at_most``)? ``kind``:
        ``cost`` (the minimum expected cost) or ``safety`` (the best achievable safety). A choice c is
        certified so when the policy taking c at ``state`` and the optimal policy elsewhere -- whose
        value bounds Q*(state, c), the best achievable after c, from the right side -- has a cost
        upper bound within the tolerance of the optimum's lower bound (a safety lower bound within
        it of the best safety's upper bound). False where that cannot be shown (a model that does
        not stop: no values on the states ahead). The optimum's bounds are tightened first by a
        refined solve from the optimal policy (:meth:`._warm.Warm.refined`, improvement within
        :data:`POLICY_TIE_REFINED`): its certified bounds, intersected with the solve's, leave the
        tolerance to the choices' values rather than to the iteration's own ties."""
        ahead = self.ahead(state)
        if not self.certifying or ahead is None:
            return False
        lo, hi = int(self.am.groups[state]), int(self.am.groups[state + 1])
        if kind not in ("cost", "safety") or not all(lo <= c < hi for c in choices):
            raise ValueError(f"tied: choices {choices} of state {state} ({kind}) are not rows {lo}..{hi - 1}")
        if kind == "cost":
            sol = self.solve(q, state, ahead)
            base, optimum = sol.policy.rows, sol.optimum
        else:
            policy, optimum = self.safest(q, state, ahead)
            base = policy.rows
        A = self.warm.ahead(ahead)
        ref = self.warm.refined(A, q, "cost" if kind == "cost" else "unsafe", base, POLICY_TIE_REFINED)
        if ref is not None:  # both bounds are sound: their intersection is too
            base = np.array(base, dtype=np.int64, copy=True)
            base[A.states] = A.rows[ref.values.sel]
            if kind == "cost":  # the least cost is at least the refined lower bound
                lower = max(optimum.lower, ref.lower_at(state))
                optimum = Bounds(max(optimum.value, lower), lower, optimum.upper)
            else:  # the best safety is at most 1 - the refined lower bound of the least unsafe value
                upper = min(optimum.upper, math.nextafter(1.0 - ref.lower_at(state), math.inf))
                optimum = Bounds(min(optimum.value, upper), min(optimum.lower, upper), upper)
        for c in choices:
            rows = np.array(base, dtype=np.int64, copy=True)
            rows[state] = c
            pv = self.warm.values_of_rows(A, q, rows)
            if pv is None:
                return False
            if kind == "cost" and not at_most(pv.cost_at(state).upper, optimum.lower, POLICY_TIE):
                return False
            if kind == "safety" and not at_most(optimum.upper, pv.safety_at(state).lower, POLICY_TIE):
                return False
        return True

    def prefetch(self, q: dict[str, float], state: int) -> bool:
        """Have a helper process compute Storm's values for ``solve(q, state)`` now, on another
        core, while this process goes on (the monitor asks for the estimate its mission reaches
        if the manoeuvre just decided does no damage); False where no helper can take it (one core,
        a threaded process, all busy). Never needed for a result: only for its time."""
        if self.certifying:  # certified solves: nothing to compute ahead
            return False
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
        """The policy's safety and expected cost from ``state`` at q, with sound bounds: on a
        stopping model from its values on all the states ahead (kept: the solve that follows
        starts from them), otherwise on its own chain from ``state``."""
        pv = self._values(policy, state, q)
        if pv is not None:
            return Evaluation(safety=pv.safety_at(state), cost=pv.cost_at(state), steps=pv.steps_at(state), sweeps=0)
        return evaluate(self.am, policy.chain(state), q)

    def _values(self, policy: Policy, state: int, q: dict[str, float]) -> PolicyValues | None:
        if not self.certifying or policy.only is None:
            return None
        ahead = self.ahead(state)
        if ahead is None:
            return None
        return self.warm.values_of_rows(self.warm.ahead(ahead), q, policy.rows)

    def safest(
        self, q: dict[str, float], state: int, ahead: np.ndarray | None = None, start: Solution | None = None
    ) -> tuple[Policy, Bounds]:
        """The policy of the best achievable safety at q, and that best safety at ``state``. On a
        stopping model by certified policy iteration on the probability of crashing first, from
        the last safest policy ``start`` carries (which then carries this one), else from Storm's
        values; Storm's values and their greedy policy where no certificate passes."""
        ahead = self.ahead(state) if ahead is None else ahead
        if self.certifying and ahead is not None:
            found = self._certified_safest(q, state, ahead, start)
            if found is not None:
                self.stats["safest_certified"] += 1
                return found
        self.stats["safest_storm"] += 1
        return self._storm_safest(q, state, ahead)

    def _certified_safest(
        self, q: dict[str, float], state: int, ahead: np.ndarray, start: Solution | None
    ) -> tuple[Policy, Bounds] | None:
        A = self.warm.ahead(ahead)
        base = start.safest_rows if start is not None and start.safest_rows is not None else None
        if base is None and self.warm_safest and start is not None and start.covers(ahead):
            base = start.policy.rows  # the min-cost policy: proper on a stopping model, as every one
        opt = self.warm.optimum(A, q, "unsafe", base) if base is not None else None
        if opt is None:
            mdp = self.built.instantiate(q, valuations=False)
            u, _ = self._unsafe_values(mdp, state, ahead)
            base = greedy(self.am, self.am.matrix(q), np.zeros(len(self.am.indptr) - 1), u)
            opt = self.warm.optimum(A, q, "unsafe", base)
        if opt is None:
            return None
        rows = np.array(base, dtype=np.int64, copy=True)
        rows[A.states] = A.rows[opt.values.sel]
        if start is not None:
            start.safest_rows = rows
        own = opt.values.safety_at(state)
        if own.lower == own.upper == 1.0:
            return Policy(self.am, rows, ahead), own  # no crash reachable: exactly 1, a graph fact
        upper = min(1.0, math.nextafter(1.0 - opt.lower_at(state), math.inf))
        best = Bounds(own.value, own.lower, max(upper, own.upper))
        if best.upper >= 1.0 and best.value >= 1.0 - NEAR_ONE and self._surely_safe(q, state):
            best = Bounds.exact(1.0)  # proven on the graph, as the checker does
        return Policy(self.am, rows, ahead), best

    def _surely_safe(self, q: dict[str, float], state: int) -> bool:
        mdp = self.built.instantiate(q, valuations=False)
        return storm.holds(
            storm.with_initial_state(mdp, state), self.checker.properties["surely_safe"], what="checking safety = 1"
        )

    def _unsafe_values(self, mdp, state: int, ahead: np.ndarray | None) -> tuple[np.ndarray, Bounds]:
        return storm.value_vectors(
            mdp,
            self.checker.properties["min_unsafe"],
            self.checker.env,
            at=state,
            hint=self._hint(ahead, self.am.crash & ~self.am.goal),
            what="checking the best achievable safety at every state ahead",
        )

    def _storm_safest(self, q: dict[str, float], state: int, ahead: np.ndarray | None) -> tuple[Policy, Bounds]:
        """Storm's best achievable safety at q and the greedy policy of its values."""
        mdp = self.built.instantiate(q, valuations=False)
        M = self.am.matrix(q)
        zeros = np.zeros(M.shape[0])
        if self.stopping:  # 1 - P[!goal U (crash & !goal)]: precise near 1 (see checker)
            u, b = self._unsafe_values(mdp, state, ahead)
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
