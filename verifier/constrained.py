"""Constrained optimal schedulers: the minimum expected cost subject to P[!crash U goal] >= p.

* Storm's ``multi(R min=? [..], P>=p [..])`` gives the optimal value (no scheduler).
* The schedulers come from the Lagrangian dual of the occupation-measure LP: for a weight w on the
  cost, the weighted objective max P - w * cost is solved by Storm's weight-vector checker with a
  deterministic scheduler. Bisecting on w finds the two adjacent Pareto vertices A (safe enough) and
  B (cheaper, not safe enough); mixing their occupation measures with the weight that puts the
  safety exactly on p gives a *memoryless randomised* scheduler that attains the optimum. A alone is
  the best deterministic scheduler among the Pareto vertices.
* The occupation-measure LP itself is solved with HiGHS (scipy) on the explicit model when it is
  small enough; its value must agree with Storm's and the scheduler's.
* Every scheduler reported is certified on its induced DTMC (built in Storm, checked by Storm, and
  solved again with scipy).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import stormpy
from scipy.optimize import linprog
from scipy.sparse.csgraph import breadth_first_order
from stormpy import developer
from stormpy.developer import storage

from generator.errors import CertificateError

from . import explicit, storm
from .analysis import Certificate, Spec, agree, ROUNDING
from .storm import Bounds

LP_MAX_CHOICES = 20000    # HiGHS took 2.4 s at 1.4e4 choices, 31 s at 3.5e4, > 150 s at 1e5 (benchmarks/constrained.py)
MARGIN = 1e-9             # aim this much above p, so a policy on the bound survives rounding
MULTI_PRECISION = "1/1000000000"   # Storm's multi() precision (absolute)
MULTI_ABS = 1e-8           # multi() is not sound: its precision is 1e-9 absolute, seen up to ~5e-9 off
MULTI_TIMEOUT = 120.0


@dataclass
class Policy:
    """A memoryless (possibly randomised) policy: one probability per choice of the explicit model."""

    probs: np.ndarray
    safety: float
    cost: float
    deterministic: bool
    source: str

    def point(self) -> dict:
        return {"cost": self.cost, "safety": self.safety}


@dataclass
class ConstrainedResult:
    threshold: float
    feasible: bool
    multi_value: float | None
    lp: dict
    optimal: Policy | None
    deterministic: Policy | None
    safest: Policy
    pareto: list[dict]
    certificate: Certificate
    checked: dict = field(default_factory=dict)      # Storm's bounds for the certified policies
    timings: dict = field(default_factory=dict)


class Explicit:
    """The instantiated MDP as arrays and the helpers the solvers and certificates share. Goal and
    crash states count as stopped (the until property and the cost both end there): they carry no
    occupation and no cost, whatever transitions the MDP gives them."""

    def __init__(self, mdp, spec: Spec, to_original: np.ndarray | None = None):
        self.to_original = to_original     # state of ``mdp`` -> state of the model the caller holds
        labels = (spec.goal, spec.crash) + ((spec.done,) if spec.done else ())
        self.ex = explicit.export(mdp, rewards=(spec.reward,), labels=labels)
        ex = self.ex
        self.mdp = mdp
        self.spec = spec
        self.T = ex.matrix
        self.groups = ex.groups
        self.S = ex.n_states
        self.R = self.T.shape[0]
        self.state_of = ex.state_of_choice
        self.cost = ex.rewards[spec.reward]
        self.goal = ex.labels[spec.goal]
        self.crash = ex.labels[spec.crash]
        self.stop = self.goal | self.crash | (ex.labels[spec.done] if spec.done else False)
        self.init = int(np.flatnonzero(ex.initial)[0])
        self.transient = ~self.stop

    def policy_matrix(self, probs: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
        Pi = sp.csr_matrix((probs, np.arange(self.R), self.groups), shape=(self.S, self.R))
        P = (Pi @ self.T).tocsr()
        r = Pi @ self.cost
        return P, r

    def evaluate(self, probs: np.ndarray) -> tuple[float, float]:
        """(safety, expected cost) of a memoryless policy, by sparse solves."""
        P, r = self.policy_matrix(probs)
        safety = explicit.reach_probability(P, self.goal, self.crash)[self.init]
        r = np.where(self.stop, 0.0, r)
        cost = explicit.expected_reward(P, r, self.stop)[self.init]
        return float(min(1.0, max(0.0, safety))), float(cost)

    def visits(self, probs: np.ndarray) -> np.ndarray:
        """Expected number of visits of each transient state (0 for stopped states)."""
        P, _ = self.policy_matrix(probs)
        t = np.flatnonzero(self.transient)
        A = (sp.identity(len(t), format="csc") - P[t][:, t].T.tocsc())
        b = (t == self.init).astype(float)
        x = np.zeros(self.S)
        if self.transient[self.init]:
            x[t] = spla.spsolve(A, b) if len(t) > 1 else b / A.toarray()[0, 0]
        return x

    def deterministic(self, scheduler, *, of_original: bool = False) -> np.ndarray:
        """A Storm scheduler as choice probabilities; ``of_original``: a scheduler of the caller's
        model (numbered before the restriction to the reachable part)."""
        probs = np.zeros(self.R)
        orig = self.to_original if (of_original and self.to_original is not None) else range(self.S)
        for s, o in zip(range(self.S), orig):
            probs[self.groups[s] + scheduler.get_choice(int(o)).get_deterministic_choice()] = 1.0
        return probs

    def mix(self, a: np.ndarray, b: np.ndarray, lam: float, fallback: np.ndarray) -> np.ndarray:
        """The memoryless policy with the occupation measure lam * x_a + (1 - lam) * x_b."""
        xa, xb = self.visits(a), self.visits(b)
        occ = lam * xa[self.state_of] * a + (1 - lam) * xb[self.state_of] * b
        total = np.add.reduceat(occ, self.groups[:-1]) if self.R else np.zeros(self.S)
        probs = np.where(total[self.state_of] > 0, occ / np.where(total[self.state_of] > 0, total[self.state_of], 1), 0)
        return np.where((total > 0)[self.state_of], probs, fallback)

    def storm_dtmc(self, probs: np.ndarray):
        """The policy's induced DTMC as a Storm model (labels and cost reward kept)."""
        P, r = self.policy_matrix(probs)
        P.sort_indices()
        coo = P.tocoo()
        b = storage.SparseMatrixBuilder[float](rows=self.S, columns=self.S, entries=P.nnz)
        b.add_next_values(coo.row.tolist(), coo.col.tolist(), coo.data.tolist())
        rewards = {self.spec.reward: storage.SparseRewardModel[float](optional_state_reward_vector=r.tolist())}
        comps = storage.SparseModelComponents[float](transition_matrix=b.build(), state_labeling=self.mdp.labeling,
                                                     reward_models=rewards)
        return storage.SparseDtmc[float](comps)


def _lp(ex: Explicit, p: float, time_limit: float | None = None) -> tuple[float, np.ndarray, float] | None:
    """The occupation-measure LP with HiGHS: (value, policy, seconds); None if infeasible."""
    live = ex.transient[ex.state_of]
    rows = np.flatnonzero(live)
    Tl, sl = ex.T[rows], ex.state_of[rows]
    t = np.flatnonzero(ex.transient)
    pos = np.full(ex.S, -1)
    pos[t] = np.arange(len(t))
    out_flow = sp.csr_matrix((np.ones(len(rows)), (pos[sl], np.arange(len(rows)))), shape=(len(t), len(rows)))
    A_eq = (out_flow - Tl[:, t].T).tocsr()
    b_eq = (t == ex.init).astype(float)
    p_goal = np.asarray(Tl[:, np.flatnonzero(ex.goal)].sum(axis=1)).ravel()
    t0 = time.perf_counter()
    options = {"time_limit": time_limit} if time_limit else {}
    res = linprog(ex.cost[rows], A_ub=-p_goal[None, :], b_ub=[-p], A_eq=A_eq, b_eq=b_eq, bounds=(0, None),
                  method="highs", options=options)
    seconds = time.perf_counter() - t0
    if res.status == 2:
        return None
    if res.status == 1:
        raise TimeoutError(f"HiGHS stopped at its limit after {seconds:.1f} s: {res.message}")
    if res.status != 0:
        raise CertificateError(f"the constrained LP did not solve: {res.message}")
    y = np.zeros(ex.R)
    y[rows] = np.maximum(res.x, 0.0)
    total = np.add.reduceat(y, ex.groups[:-1])
    probs = np.where(total[ex.state_of] > 1e-300, y / np.where(total[ex.state_of] > 1e-300, total[ex.state_of], 1), 0)
    return float(res.fun), probs, seconds


def _rebased(mdp, reward: str):
    """The part of ``mdp`` reachable from its initial state, renumbered so that the initial state is
    state 0 (then the others in their old order): (the new MDP, new -> old state indices). Labels,
    the cost reward and the action names are kept; state valuations are read from the old model."""
    labels = list(mdp.labeling.get_labels())
    ex = explicit.export(mdp, rewards=(reward,), labels=tuple(lab for lab in labels if lab != "init"))
    S = ex.n_states
    init = int(np.flatnonzero(ex.initial)[0])
    coo = ex.matrix.tocoo()
    graph = sp.csr_matrix((np.ones(ex.matrix.nnz), (ex.state_of_choice[coo.row], coo.col)), shape=(S, S))
    reach = breadth_first_order(graph, init, directed=True, return_predecessors=False)
    order = np.concatenate([[init], np.sort(reach[reach != init])]).astype(np.int64)
    counts = np.diff(ex.groups)[order]
    rows = np.concatenate([np.arange(ex.groups[o], ex.groups[o + 1]) for o in order])
    sub = ex.matrix[rows][:, order].tocsr()
    sub.sort_indices()
    n, R = len(order), len(rows)
    b = storage.SparseMatrixBuilder[float](rows=R, columns=n, entries=sub.nnz, force_dimensions=True,
                                           has_custom_row_grouping=True, row_groups=n)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    sc = sub.tocoo()
    for i in range(n):
        b.new_row_group(int(starts[i]))
        lo, hi = sub.indptr[starts[i]], sub.indptr[starts[i] + counts[i]]
        if hi > lo:
            b.add_next_values(sc.row[lo:hi].tolist(), sc.col[lo:hi].tolist(), sc.data[lo:hi].tolist())
    labeling = storage.StateLabeling(n)
    for lab in labels:
        labeling.add_label(lab)
        states = ex.initial if lab == "init" else ex.labels[lab]
        labeling.set_states(lab, storage.BitVector(n, [int(i) for i in np.flatnonzero(states[order])]))
    rewards = {reward: storage.SparseRewardModel[float](
        optional_state_action_reward_vector=ex.rewards[reward][rows].tolist())}
    comps = storage.SparseModelComponents[float](transition_matrix=b.build(), state_labeling=labeling,
                                                 reward_models=rewards)
    if ex.actions is not None:
        choices = storage.ChoiceLabeling(R)
        acts = ex.actions[rows]
        for k, name in enumerate(ex.action_names):
            idx = np.flatnonzero(acts == k)
            if len(idx):
                choices.add_label(name)
                choices.set_choices(name, storage.BitVector(R, idx.tolist()))
        comps.choice_labeling = choices
    return storage.SparseMdp[float](comps), order


class Solver:
    """Constrained planning on one instantiated MDP."""

    def __init__(self, mdp, program, spec: Spec, precision: float = 1e-6):
        self.program, self.spec, self.precision = program, spec, precision
        self.to_original = None
        self.original = mdp
        if mdp.initial_states[0] != 0:
            # Re-planning from another state (the monitor, verify --from-state): the schedulers of
            # Storm's weighted-sum checker (through its multi-objective preprocessing) were seen to be
            # wrong unless the initial state is state 0 -- a safest vertex of safety 0.77 where Pmax is
            # 0.99995. A freshly built model starts in state 0; a moved initial state gets the
            # reachable part renumbered from it.
            mdp, self.to_original = _rebased(mdp, spec.reward)
        self.mdp = mdp
        self.env = storm.sound_environment(precision)
        # policies sit on the threshold by design: their re-check needs tighter bounds to decide p
        self.dtmc_env = storm.sound_environment(min(precision, 1e-10))
        self.ex = Explicit(mdp, spec, self.to_original)
        self._check_stopping()
        r = f'R{{"{spec.reward}"}}'
        pareto = f"multi({r}min=? [ {spec.finish} ], Pmax=? [ {spec.safety} ])"
        formula = storm.parse_property(pareto, program).get_raw_formula()
        self.checker, self.reverse = storm.run(developer.create_weight_vector_checker, self.env, mdp, formula, True,
                                               what="preparing the weighted-sum checker")
        self.checker.set_weighted_precision(1e-10)
        self._cache: dict[float, Policy] = {}

    def _check_stopping(self) -> None:
        """The occupation-measure formulation needs every scheduler to end in goal or crash."""
        from generator.errors import UsageError

        ex = self.ex
        if self.spec.done and not np.array_equal(ex.ex.labels[self.spec.done], ex.goal | ex.crash):
            raise UsageError(f"constrained mode needs the label \"{self.spec.done}\" to be exactly goal | crash",
                             hint="pass --done-label '' to use goal | crash")
        if ex.stop[ex.init]:
            raise UsageError("the initial state is already goal or crash: there is nothing to plan")
        text = f'Pmin=? [ F ("{self.spec.goal}" | "{self.spec.crash}") ]'
        res = storm.run(stormpy.model_checking, self.mdp, storm.parse_property(text, self.program),
                        environment=self.env, what="checking that every scheduler ends")
        ends = Bounds.of(res[self.mdp.initial_states[0]])
        if ends.upper < 1.0 - 1e-12:
            raise UsageError(f"constrained mode needs every scheduler to end in goal or crash almost surely; "
                             f"some scheduler avoids both forever (Pmin[F goal|crash] = {ends.value:.6g})",
                             hint="make every cycle leave with positive probability, or use --mode penalty")

    def vertex(self, w: float) -> Policy:
        """The deterministic scheduler optimal for max P - w * cost (a Pareto vertex)."""
        if w in self._cache:
            return self._cache[w]
        storm.run(self.checker.check, self.env, [w, 1.0], what="a weighted-sum check")
        sched = self.reverse.create_memory_scheduler_from_product_scheduler(self.checker.compute_scheduler())
        probs = self.ex.deterministic(sched.get_memoryless_scheduler_for_memory_state(0))
        safety, cost = self.ex.evaluate(probs)
        pol = Policy(probs, safety, cost, True, f"Pareto vertex, cost weight {w:.3g}")
        self._cache[w] = pol
        return pol

    def multi_value(self, p: float, timeout: float = MULTI_TIMEOUT) -> tuple[float | None, str | None]:
        """Storm's multi(R min, P>=p) value and a note (why there is none). Storm's multi-objective
        engine can fail to terminate on degenerate models, so it runs under a time limit."""
        r = f'R{{"{self.spec.reward}"}}'
        text = f"multi({r}min=? [ {self.spec.finish} ], P>={p!r} [ {self.spec.safety} ])"
        prop = storm.parse_property(text, self.program)
        mdp, init = self.mdp, self.mdp.initial_states[0]

        def value():
            env = storm.sound_environment(self.precision)
            env.modelchecker().multi().precision = stormpy.Rational(MULTI_PRECISION)
            v = stormpy.model_checking(mdp, prop, environment=env)[init]
            return float(getattr(v, "value", v))

        try:
            v = storm.run_with_timeout(value, seconds=timeout, what="Storm's multi() query")
        except TimeoutError as e:
            return None, str(e)
        if np.isinf(v) or np.isnan(v):
            return None, f"Storm's multi() returned {v}"
        return v, None

    def _split(self, b: Policy, a: Policy) -> Policy | None:
        """The vertex between b (cheaper, less safe) and a found at their tie weight; None if adjacent."""
        if a.cost - b.cost <= 1e-12 * max(1.0, abs(a.cost)) or a.safety - b.safety <= 1e-15:
            return None
        w = (a.safety - b.safety) / (a.cost - b.cost)
        v = self.vertex(w)
        gain = (v.safety - w * v.cost) - (a.safety - w * a.cost)
        if gain <= 1e-12 * max(1.0, abs(w * a.cost)) or v is a or v is b:
            return None
        return v

    def extremes(self) -> tuple[Policy, Policy]:
        """(cheapest, safest): the min-cost scheduler preferring safety among ties, and the safest
        scheduler preferring low cost among ties."""
        return self.vertex(1e6), self.vertex(1e-12)

    def around(self, aim: float) -> tuple[Policy, Policy | None]:
        """The cheapest vertex with safety >= aim and its cheaper neighbour on the front (dichotomic
        search: each weighted check finds a new vertex between the two or proves them adjacent)."""
        b, a = self.extremes()
        if b.safety >= aim - ROUNDING:
            return b, None
        while True:
            v = self._split(b, a)
            if v is None:
                return a, b
            if v.safety >= aim - ROUNDING:
                a = v
            else:
                b = v

    def front(self, max_vertices: int = 12) -> list[Policy]:
        """Pareto vertices (cost vs safety) from the cheapest to the safest policy, breadth first."""
        cheapest, safest = self.extremes()
        found = [cheapest] if (safest.cost, safest.safety) == (cheapest.cost, cheapest.safety) else [cheapest, safest]
        queue = [(cheapest, safest)] if len(found) == 2 else []
        self.front_truncated = False
        while queue:
            if len(found) >= max_vertices:
                self.front_truncated = True
                break
            b, a = queue.pop(0)
            v = self._split(b, a)
            if v is not None:
                found.append(v)
                queue += [(b, v), (v, a)]
        return sorted(found, key=lambda q: (q.safety, -q.cost))

    def solve(self, p: float, *, pmax: Bounds, use_lp: bool | None = None,
              penalty_scheduler=None, safest_scheduler=None) -> ConstrainedResult:
        t = {}
        t0 = time.perf_counter()
        cert = Certificate()
        cheapest, safest = self.extremes()
        if safest_scheduler is not None:
            # Storm's own max-safety scheduler: the weighted-sum vertex at a vanishing cost weight was
            # seen to fall short of Pmax from some re-planning states (its product scheduler's memory)
            probs = self.ex.deterministic(safest_scheduler, of_original=True)
            safety, cost = self.ex.evaluate(probs)
            if safety > safest.safety + 1e-12:
                safest = Policy(probs, safety, cost, True, "Storm's max-safety scheduler")
                self._cache[0.0] = safest
        if penalty_scheduler is not None:
            # the min-cost scheduler (ties broken by Storm) may be cheaper than the weighted vertex
            probs = self.ex.deterministic(penalty_scheduler, of_original=True)
            safety, cost = self.ex.evaluate(probs)
            if cost < cheapest.cost - 1e-12 * max(1.0, abs(cost)) or (cost <= cheapest.cost and safety > cheapest.safety):
                cheapest = Policy(probs, safety, cost, True, "min-cost scheduler")
                self._cache[float("inf")] = cheapest
        # feasible only if a vertex really reaches p (a policy within rounding below p is not enough)
        feasible = pmax.upper >= p and max(safest.safety, cheapest.safety) >= p - ROUNDING
        aim = min(p + MARGIN, max(safest.safety, cheapest.safety)) if feasible else p
        optimal = deterministic = None
        if feasible:
            lo, hi = (cheapest, None) if cheapest.safety >= aim - ROUNDING else self.around(aim)
            deterministic = lo
            if hi is None:
                optimal = lo
            else:
                lam = min(1.0, max(0.0, (aim - hi.safety) / (lo.safety - hi.safety)))
                probs = self.ex.mix(lo.probs, hi.probs, lam, fallback=safest.probs)
                safety, cost = self.ex.evaluate(probs)
                optimal = Policy(probs, safety, cost, False,
                                 f"occupation-measure mixture of two adjacent Pareto vertices ({lam:.6f} on the safer)")
        t["lagrange"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        pareto = [v.point() for v in self.front()]
        truncated = self.front_truncated
        t["pareto"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        multi_note = None
        multi = None
        if feasible and aim < pmax.lower - 1e-12:
            multi, multi_note = self.multi_value(aim)
        elif feasible:
            # on the boundary Storm cannot separate p from Pmax, and its multi() was seen not to
            # terminate there (stormpy 2.0.0); the LP and the DTMC re-checks still certify the result
            multi_note = "p is not below Pmax's sound lower bound: Storm's multi() is not asked on the boundary"
        t["multi"] = time.perf_counter() - t0
        lp: dict = {"solved": False}
        exact = lambda v: Bounds(v, v, v)
        if use_lp is None:
            use_lp = self.ex.R <= LP_MAX_CHOICES
        t0 = time.perf_counter()
        if feasible and use_lp:
            sol = _lp(self.ex, aim)
            if sol is None:
                lp = {"solved": False, "reason": "the LP is infeasible"}
                cert.add("the LP agrees that p is feasible", exact(1.0), exact(0.0), False,
                         "HiGHS found no occupation measure with P >= p although a certified policy has one")
            else:
                value, probs, seconds = sol
                safety, cost = self.ex.evaluate(probs)
                lp = {"solved": True, "value": value, "seconds": seconds, "choices": self.ex.R,
                      "policy_cost": cost, "policy_safety": safety}
                if optimal is not None and safety >= p - ROUNDING and \
                        cost < optimal.cost - 1e-9 * max(1.0, abs(optimal.cost)):
                    # the vertex search missed the optimum (a weighted-sum vertex off the true
                    # front): the LP's own policy, certified below like any other, replaces it
                    optimal = Policy(probs, safety, cost, False, "HiGHS occupation-measure LP policy")
                    lp["replaced_vertex_mixture"] = True
        elif feasible:
            lp = {"solved": False, "reason": f"{self.ex.R} choices > {LP_MAX_CHOICES}: the LP is not solved "
                                             f"(HiGHS takes minutes at this size)"}
        t["lp"] = time.perf_counter() - t0

        # certificates
        t0 = time.perf_counter()
        checked = {}
        for name, pol in (("optimal", optimal), ("deterministic", deterministic), ("safest", safest)):
            if pol is None:
                continue
            b_safety, b_cost = self._storm_check(pol.probs)
            checked[name] = {"safety": b_safety.as_dict(), "cost": b_cost.as_dict()}
            how = "Storm (sound) on the DTMC built from the policy vs scipy sparse solve"
            cert.add(f"{name} scheduler: safety", b_safety, exact(pol.safety),
                     agree(b_safety, exact(pol.safety), ROUNDING), how)
            cert.add(f"{name} scheduler: cost", b_cost, exact(pol.cost), agree(b_cost, exact(pol.cost), ROUNDING), how)
            if name != "safest":
                cert.add(f"{name} scheduler meets the threshold", exact(p), b_safety,
                         pol.safety >= p - ROUNDING and b_safety.upper >= p - ROUNDING,
                         "the policy's safety (scipy, inside Storm's bounds) vs p, up to rounding")
        cert.add("safest scheduler attains Pmax", pmax, exact(safest.safety),
                 agree(pmax, exact(safest.safety), 2 * self.precision),
                 "weighted-sum vertex at a vanishing cost weight vs Storm's Pmax")
        if optimal is not None and multi is not None:
            cert.add("optimum equals Storm's multi() value", exact(multi), exact(optimal.cost),
                     agree(exact(multi), exact(optimal.cost), 1e-6, MULTI_ABS),
                     "certified cost vs multi(), 1e-6 relative (+ multi()'s absolute precision)")
        if optimal is not None and lp.get("solved"):
            cert.add("the LP's own policy attains the LP value", exact(lp["value"]), exact(lp["policy_cost"]),
                     agree(exact(lp["value"]), exact(lp["policy_cost"]), 1e-6)
                     and lp["policy_safety"] >= p - 1e-6, "scipy re-evaluation of the HiGHS policy")
            cert.add("LP value equals the optimum", exact(optimal.cost), exact(lp["value"]),
                     agree(exact(optimal.cost), exact(lp["value"]), 1e-6), "HiGHS LP vs certified cost, 1e-6 relative")
            if multi is not None:
                cert.add("LP value equals Storm's multi() value", exact(multi), exact(lp["value"]),
                         agree(exact(multi), exact(lp["value"]), 1e-6, MULTI_ABS),
                         "HiGHS LP vs multi(), 1e-6 relative (+ multi()'s absolute precision)")
        t["certify"] = time.perf_counter() - t0
        if multi_note:
            lp["multi_note"] = multi_note
        lp["pareto_truncated"] = truncated
        lp["optimality_confirmed"] = optimal is not None and (multi is not None or lp.get("solved", False))
        return ConstrainedResult(threshold=p, feasible=feasible, multi_value=multi, lp=lp, optimal=optimal,
                                 deterministic=deterministic, safest=safest, pareto=pareto, certificate=cert,
                                 checked=checked, timings=t)

    def _storm_check(self, probs: np.ndarray) -> tuple[Bounds, Bounds]:
        dtmc = self.ex.storm_dtmc(probs)
        r = f'R{{"{self.spec.reward}"}}'
        out = []
        for text in (f"P=? [ {self.spec.safety} ]", f"{r}=? [ {self.spec.finish} ]"):
            res = storm.run(stormpy.model_checking, dtmc, storm.parse_property(text, self.program),
                            environment=self.dtmc_env, what=f"re-checking {text} on a policy's DTMC")
            out.append(Bounds.of(res[self.ex.init]))
        return out[0], out[1]

    def export(self, pol: Policy, variables: list[str], path, objective: str) -> dict:
        """Write a memoryless (possibly randomised) scheduler as JSON: for each state reachable under
        it, the state valuation and {action: probability}."""

        P, _ = self.ex.policy_matrix(pol.probs)
        reach = np.sort(breadth_first_order(P, self.ex.init, directed=True, return_predecessors=False))
        sv = self.original.state_valuations
        em = self.program.expression_manager
        cols = [sv.get_values_states(em.get_variable(v)) for v in variables]
        if self.to_original is not None:      # our states are a renumbered part of the original's
            cols = [[c[int(o)] for o in self.to_original] for c in cols]
        rows, randomised = [], 0
        for s in reach:
            lo, hi = self.ex.groups[s], self.ex.groups[s + 1]
            dist = {(self.ex.ex.action_of(c) or f"choice{c - lo}"): float(pol.probs[c])
                    for c in range(lo, hi) if pol.probs[c] > 0}
            randomised += len(dist) > 1
            rows.append([int(c[s]) if not isinstance(c[s], bool) else c[s] for c in cols] + [dist])
        kind = "memoryless deterministic" if pol.deterministic else "memoryless randomised"
        doc = {"schema": "twinguard.scheduler/1", "objective": objective, "kind": kind,
               "variables": variables + ["action"], "initial_state": int(np.searchsorted(reach, self.ex.init)),
               "states": rows, "source": pol.source}
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(doc, separators=(",", ":")) + "\n")
        return {"path": str(path), "objective": objective, "kind": kind, "reachable_states": len(rows),
                "randomised_states": randomised, "source": pol.source}
