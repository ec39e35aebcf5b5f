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

import time
from dataclasses import dataclass, field

import numpy as np

from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.tolerances import MARGIN, ROUNDING

from ._lp import LP_MAX_CHOICES, solve_lp
from ._policy import Policy, PolicyModel, is_deterministic
from .certificate import Certificate, agree
from .checker import Checker
from .spec import Spec

MULTI_PRECISION = "1/1000000000"  # Storm's multi() precision (absolute)
# multi() is not sound: its precision is 1e-9 absolute, but its value was seen 1.2e-8 off (a 2-state
# model whose optimum is 0); it is a cross-check of the certified cost, never the certificate itself
MULTI_ABS = 1e-7
MULTI_TIMEOUT = 120.0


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
    checked: dict = field(default_factory=dict)  # Storm's bounds for the certified policies
    timings: dict = field(default_factory=dict)


class Solver:
    """Constrained planning on one instantiated MDP."""

    def __init__(self, mdp: storm.Model, program: storm.Program, spec: Spec, precision: float = 1e-6) -> None:
        self.program, self.spec, self.precision = program, spec, precision
        self.to_original = None
        self.original = mdp
        if storm.initial_state(mdp, what="constrained planning") != 0:
            # Re-planning from another state (the monitor, verify --from-state): the schedulers of
            # Storm's weighted-sum checker (through its multi-objective preprocessing) were seen to be
            # wrong unless the initial state is state 0 -- a safest vertex of safety 0.77 where Pmax is
            # 0.99995. A freshly built model starts in state 0; a moved initial state gets the
            # reachable part renumbered from it.
            mdp, self.to_original = storm.restrict_to_reachable(mdp, spec.reward)
        self.mdp = mdp
        self.env = storm.sound_environment(precision)
        self.pm = PolicyModel(mdp, spec, self.to_original)
        # policies sit on the threshold by design: their re-check needs tighter bounds to decide p
        self.dtmc_checker = Checker(program, spec, min(precision, 1e-10))
        self._check_stopping()
        pareto = f"multi({spec.cost}min=? [ {spec.finish} ], Pmax=? [ {spec.safety} ])"
        self.weighted = storm.WeightedSum(mdp, storm.parse_property(pareto, program))
        self._cache: dict[float, Policy] = {}
        self.front_truncated = False

    def _check_stopping(self) -> None:
        """The occupation-measure formulation needs every scheduler to end in goal or crash."""
        pm = self.pm
        if pm.done is not None and not np.array_equal(pm.done, pm.goal | pm.crash):
            raise UsageError(
                f"constrained mode needs the label \"{self.spec.done}\" to be exactly goal | crash",
                hint="pass --done-label '' to use goal | crash",
            )
        if pm.stop[pm.init]:
            raise UsageError("the initial state is already goal or crash: there is nothing to plan")
        text = f'Pmin=? [ F ("{self.spec.goal}" | "{self.spec.crash}") ]'
        ends = storm.value(
            self.mdp, storm.parse_property(text, self.program), self.env, what="checking that every scheduler ends"
        )
        if ends.upper < 1.0 - 1e-12:
            raise UsageError(
                f"constrained mode needs every scheduler to end in goal or crash almost surely; "
                f"some scheduler avoids both forever (Pmin[F goal|crash] = {ends.value:.6g})",
                hint="make every cycle leave with positive probability, or use --mode penalty",
            )

    # -- the Pareto front -------------------------------------------------------------------------
    def vertex(self, w: float) -> Policy:
        """The deterministic scheduler optimal for max P - w * cost (a Pareto vertex)."""
        if w not in self._cache:
            probs = self.pm.deterministic(self.weighted.choices(w))
            safety, cost = self.pm.evaluate(probs)
            self._cache[w] = Policy(probs, safety, cost, True, f"Pareto vertex, cost weight {w:.3g}")
        return self._cache[w]

    def multi_value(self, p: float, timeout: float | None = None) -> tuple[float | None, str | None]:
        """Storm's multi(R min, P>=p) value and a note (why there is none); ``timeout``: seconds,
        default MULTI_TIMEOUT (read at the call)."""
        timeout = MULTI_TIMEOUT if timeout is None else timeout
        text = f"multi({self.spec.cost}min=? [ {self.spec.finish} ], P>={p!r} [ {self.spec.safety} ])"
        prop = storm.parse_property(text, self.program)
        try:
            v = storm.multi_value(
                self.mdp, prop, precision=self.precision, multi_precision=MULTI_PRECISION, timeout=timeout
            )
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

    # -- solving -----------------------------------------------------------------------------------
    def _known(self, penalty_scheduler, safest_scheduler) -> tuple[Policy, Policy]:
        """The cheapest and safest vertices, improved by the caller's Storm schedulers: Storm's own
        max-safety scheduler (the vertex at a vanishing cost weight was seen to fall short of Pmax from
        some re-planning states: its product scheduler's memory) and the min-cost scheduler (ties
        broken by Storm, possibly cheaper than the weighted vertex)."""
        cheapest, safest = self.extremes()
        n = self.original.nr_states
        if safest_scheduler is not None:
            probs = self.pm.deterministic(self.pm.of_original(storm.scheduler_choices(safest_scheduler, n)))
            safety, cost = self.pm.evaluate(probs)
            if safety > safest.safety + 1e-12:
                safest = Policy(probs, safety, cost, True, "Storm's max-safety scheduler")
                self._cache[0.0] = safest
        if penalty_scheduler is not None:
            probs = self.pm.deterministic(self.pm.of_original(storm.scheduler_choices(penalty_scheduler, n)))
            safety, cost = self.pm.evaluate(probs)
            if cost < cheapest.cost - 1e-12 * max(1.0, abs(cost)) or (
                cost <= cheapest.cost and safety > cheapest.safety
            ):
                cheapest = Policy(probs, safety, cost, True, "min-cost scheduler")
                self._cache[float("inf")] = cheapest
        return cheapest, safest

    def _optimum(self, aim: float, cheapest: Policy, safest: Policy) -> tuple[Policy, Policy]:
        """(optimal, best deterministic vertex) for safety >= aim: the vertex itself when the cheaper
        neighbour is not needed, otherwise the occupation-measure mixture of the two."""
        lo, hi = (cheapest, None) if cheapest.safety >= aim - ROUNDING else self.around(aim)
        if hi is None:
            return lo, lo
        lam = min(1.0, max(0.0, (aim - hi.safety) / (lo.safety - hi.safety)))
        probs = self.pm.mix(lo.probs, hi.probs, lam, fallback=safest.probs)
        safety, cost = self.pm.evaluate(probs)
        return Policy(
            probs,
            safety,
            cost,
            False,
            f"occupation-measure mixture of two adjacent Pareto vertices ({lam:.6f} on the safer)",
        ), lo

    def _lp(
        self, aim: float, p: float, optimal: Policy | None, cert: Certificate, fallback: np.ndarray
    ) -> tuple[dict, Policy | None]:
        sol = solve_lp(self.pm, aim, fallback)
        if sol is None:
            cert.add(
                "the LP agrees that p is feasible",
                Bounds.exact(1.0),
                Bounds.exact(0.0),
                False,
                "HiGHS found no occupation measure with P >= p although a certified policy has one",
            )
            return {"solved": False, "reason": "the LP is infeasible"}, optimal
        value, probs, seconds = sol
        safety, cost = self.pm.evaluate(probs)
        lp = {
            "solved": True,
            "value": value,
            "seconds": seconds,
            "choices": self.pm.R,
            "policy_cost": cost,
            "policy_safety": safety,
        }
        if (
            optimal is not None
            and safety >= p - ROUNDING
            and cost < optimal.cost - ROUNDING * max(1.0, abs(optimal.cost))
        ):
            # the vertex search missed the optimum (a weighted-sum vertex off the true front): the
            # LP's own policy, certified like any other, replaces it
            optimal = Policy(probs, safety, cost, is_deterministic(probs), "HiGHS occupation-measure LP policy")
            lp["replaced_vertex_mixture"] = True
        return lp, optimal

    def solve(
        self,
        p: float,
        *,
        pmax: Bounds,
        use_lp: bool | None = None,
        penalty_scheduler: storm.Scheduler | None = None,
        safest_scheduler: storm.Scheduler | None = None,
        front: bool = True,
    ) -> ConstrainedResult:
        """The constrained optimum for safety >= p, certified; ``front``: also list the Pareto
        front's vertices for the report (the monitor, which logs none, leaves it out)."""
        t = {}
        t0 = time.perf_counter()
        cert = Certificate()
        cheapest, safest = self._known(penalty_scheduler, safest_scheduler)
        # feasible only if a vertex really reaches p (a policy within rounding below p is not enough)
        feasible = pmax.upper >= p and max(safest.safety, cheapest.safety) >= p - ROUNDING
        aim = min(p + MARGIN, max(safest.safety, cheapest.safety)) if feasible else p
        optimal, deterministic = self._optimum(aim, cheapest, safest) if feasible else (None, None)
        t["lagrange"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        pareto = [v.point() for v in self.front()] if front else []
        t["pareto"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        multi = multi_note = None
        if feasible and aim < pmax.lower - 1e-12:
            multi, multi_note = self.multi_value(aim)
        elif feasible:
            # on the boundary Storm cannot separate p from Pmax, and its multi() was seen not to
            # terminate there (stormpy 2.0.0); the LP and the DTMC re-checks still certify the result
            multi_note = "p is not below Pmax's sound lower bound: Storm's multi() is not asked on the boundary"
        t["multi"] = time.perf_counter() - t0
        lp: dict = {"solved": False}
        if use_lp is None:
            use_lp = self.pm.R <= LP_MAX_CHOICES
        t0 = time.perf_counter()
        if feasible and use_lp:
            lp, optimal = self._lp(aim, p, optimal, cert, fallback=safest.probs)
        elif feasible:
            lp = {
                "solved": False,
                "reason": f"{self.pm.R} choices > {LP_MAX_CHOICES}: the LP is not solved "
                f"(HiGHS takes minutes at this size)",
            }
        t["lp"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        checked = self._certify(
            cert, p, pmax, {"optimal": optimal, "deterministic": deterministic, "safest": safest}, multi, lp
        )
        t["certify"] = time.perf_counter() - t0
        if multi_note:
            lp["multi_note"] = multi_note
        lp["pareto_truncated"] = self.front_truncated
        lp["optimality_confirmed"] = optimal is not None and (multi is not None or lp.get("solved", False))
        return ConstrainedResult(
            threshold=p,
            feasible=feasible,
            multi_value=multi,
            lp=lp,
            optimal=optimal,
            deterministic=deterministic,
            safest=safest,
            pareto=pareto,
            certificate=cert,
            checked=checked,
            timings=t,
        )

    def _certify(self, cert: Certificate, p: float, pmax: Bounds, policies: dict, multi, lp: dict) -> dict:
        """Every reported policy re-checked by Storm on its own DTMC and by scipy; the optimum
        against multi() and the LP."""
        exact = Bounds.exact
        checked = {}
        for name, pol in policies.items():
            if pol is None:
                continue
            b_safety, b_cost = self._storm_check(pol.probs)
            checked[name] = {"safety": b_safety.as_dict(), "cost": b_cost.as_dict()}
            how = "Storm (sound) on the DTMC built from the policy vs scipy sparse solve"
            cert.add(
                f"{name} scheduler: safety",
                b_safety,
                exact(pol.safety),
                agree(b_safety, exact(pol.safety), ROUNDING),
                how,
            )
            cert.add(f"{name} scheduler: cost", b_cost, exact(pol.cost), agree(b_cost, exact(pol.cost), ROUNDING), how)
            if name != "safest":
                cert.add(
                    f"{name} scheduler meets the threshold",
                    exact(p),
                    b_safety,
                    pol.safety >= p - ROUNDING and b_safety.upper >= p - ROUNDING,
                    "the policy's safety (scipy, inside Storm's bounds) vs p, up to rounding",
                )
        safest, optimal = policies["safest"], policies["optimal"]
        cert.add(
            "safest scheduler attains Pmax",
            pmax,
            exact(safest.safety),
            agree(pmax, exact(safest.safety), 2 * self.precision),
            "weighted-sum vertex at a vanishing cost weight vs Storm's Pmax",
        )
        if optimal is not None and multi is not None:
            cert.add(
                "optimum equals Storm's multi() value",
                exact(multi),
                exact(optimal.cost),
                agree(exact(multi), exact(optimal.cost), 1e-6, MULTI_ABS),
                "certified cost vs multi(), 1e-6 relative (+ multi()'s absolute precision)",
            )
        if optimal is not None and lp.get("solved"):
            cert.add(
                "the LP's own policy attains the LP value",
                exact(lp["value"]),
                exact(lp["policy_cost"]),
                agree(exact(lp["value"]), exact(lp["policy_cost"]), 1e-6) and lp["policy_safety"] >= p - 1e-6,
                "scipy re-evaluation of the HiGHS policy",
            )
            cert.add(
                "LP value equals the optimum",
                exact(optimal.cost),
                exact(lp["value"]),
                agree(exact(optimal.cost), exact(lp["value"]), 1e-6),
                "HiGHS LP vs certified cost, 1e-6 relative",
            )
            if multi is not None:
                cert.add(
                    "LP value equals Storm's multi() value",
                    exact(multi),
                    exact(lp["value"]),
                    agree(exact(multi), exact(lp["value"]), 1e-6, MULTI_ABS),
                    "HiGHS LP vs multi(), 1e-6 relative (+ multi()'s absolute precision)",
                )
        return checked

    def _storm_check(self, probs: np.ndarray) -> tuple[Bounds, Bounds]:
        """Storm's sound safety and cost of a policy's own DTMC (tighter precision than the MDP's)."""
        dtmc = self.pm.storm_dtmc(probs)
        safety = self.dtmc_checker.safety(dtmc, dtmc=True, stopping=True)  # _check_stopping holds
        return safety, self.dtmc_checker.value(dtmc, "dtmc_cost")
