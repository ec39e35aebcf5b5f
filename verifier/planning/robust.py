"""Robust plans over a box of parameters, and their certificates.

The plan (:meth:`RobustPlanner.plan`) comes from robust value iteration on the affine arrays
(twinguard.verifier.planning._robust_vi: nature picks q in the box B at every state, against the plan):

* ``penalty`` mode -- the scheduler of minimum *worst-case* expected cost, the failure cost
  included (the robust twin of the min-cost scheduler; it meets p only if its certified worst-case
  safety does);
* ``safety`` (and ``constrained``) mode -- the scheduler of maximum worst-case safety; among the
  choices within 1e-9 of a state's robust optimum it takes the one of least worst-case cost
  (cheapest among the safest: a robust "cheapest scheduler meeting p" would need randomisation
  against every q and is not computed).

The certificate (:meth:`RobustPlanner.certify`) is Storm's: the plan's induced parametric chain is
checked over the whole box by parameter lifting (twinguard.verifier.storm._lifting), which proves the value
iteration's lower bound of its safety and upper bound of its cost for every q in B (the same
relaxation, computed independently), and Storm's sound values at the box's corners give the
attained side (the worst case lies between). A proven bound beyond a value Storm attains is a
CertificateError. The verdict holds only if the proven lower bound >= p.
Storm's interval MDP (robust resolution) cross-checks the robust optimum of safety
(:meth:`RobustPlanner.storm_cross_check`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds, verdict_of
from twinguard.verifier.core.errors import CertificateError, UsageError
from twinguard.verifier.core.tolerances import TIE, at_least, at_most

from ._robust_box import Box
from ._robust_vi import Robust, RobustArrays, Structure, deterministic
from .affine import AffineModel, NotAffine
from .checker import Checker


@dataclass
class RobustPlan:
    box: Box
    state: int
    rows: np.ndarray  # global row per state
    objective: str  # min_worst_case_cost | max_worst_case_safety
    safety: Bounds  # robust value iteration: the plan's worst-case safety (sound bounds)
    cost: Bounds  # ... its worst-case expected cost
    max_safety: Bounds  # the robust optimum of safety over all schedulers
    timings: dict = field(default_factory=dict)

    def local_choices(self, groups: np.ndarray) -> np.ndarray:
        return self.rows - groups[:-1]


class RobustPlanner:
    """A parametric model's affine arrays and graph levels (once), then plans per box."""

    def __init__(self, built, checker: Checker, *, stopping: bool, precision: float = 1e-6):
        if not built.is_parametric:
            raise UsageError("robust planning needs the parametric model (build it without values)")
        if not stopping:
            raise UsageError(
                "robust planning needs a model where every scheduler ends in goal or crash almost "
                "surely (the robust value iteration's upper bounds rely on it)",
                hint="use a point estimator (cvar, map, ...) for this model",
            )
        try:
            self.am = AffineModel.of(built, checker.spec)
        except NotAffine as e:
            raise UsageError(f"robust planning needs every probability affine in one parameter: {e}") from None
        if not self.am.multilinear:
            raise UsageError(
                "robust planning needs every probability multilinear in the parameters (no q^2): the "
                "worst case over the box is then at one of its corners",
                hint="use a point estimator (cvar, map, ...) for this model",
            )
        self.built, self.checker, self.stopping, self.precision = built, checker, stopping, precision
        self.structure = Structure(self.am)
        self._template = None
        # the last box's arrays and robust safety optimum: a step that plans the cheap policy and
        # then the safest one over the same box solves the safety optimum once (a pure function
        # of the box, so keeping it changes no number)
        self._last: tuple[tuple, RobustArrays, Robust] | None = None

    @property
    def groups(self) -> np.ndarray:
        return self.am.groups

    def arrays(self, box: Box) -> RobustArrays:
        return RobustArrays(self.am, box, self.structure)

    def plan(self, box: Box, *, mode: str = "penalty", state: int | None = None) -> RobustPlan:
        s = storm.initial_state(self.built.model, what="robust planning") if state is None else int(state)
        t: dict[str, float] = {}
        t0 = time.perf_counter()
        ra, safest = self._safety_optimum(box)
        t["robust_safety"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        if mode == "penalty":
            rows, objective = ra.solve("cost", precision=self.precision).rows, "min_worst_case_cost"
        else:
            allowed = ra.near_optimal_rows(safest.lower, TIE)
            rows, objective = ra.solve("cost", precision=self.precision, allowed=allowed).rows, "max_worst_case_safety"
        t["robust_cost"] = time.perf_counter() - t0
        assert rows is not None  # an optimum (no policy given) has its rows
        t0 = time.perf_counter()
        probs = deterministic(self.am, rows)
        safety = ra.solve("safety", precision=self.precision, policy=probs).at(s)
        cost = ra.solve("cost", precision=self.precision, policy=probs).at(s)
        t["robust_evaluate"] = time.perf_counter() - t0
        return RobustPlan(
            box=box,
            state=s,
            rows=rows,
            objective=objective,
            safety=safety,
            cost=cost,
            max_safety=safest.at(s),
            timings=t,
        )

    def _safety_optimum(self, box: Box) -> tuple[RobustArrays, Robust]:
        """The box's arrays and its robust safety optimum, kept for the last box."""
        key = tuple((name, box.lo(name), box.hi(name)) for name in sorted(box.names))
        if self._last is None or self._last[0] != key:
            ra = self.arrays(box)
            self._last = (key, ra, ra.solve("safety", precision=self.precision))
        return self._last[1], self._last[2]

    def evaluate_rows(self, box: Box, probs: np.ndarray, state: int) -> tuple[Bounds, Bounds]:
        """A (possibly randomised) policy's robust safety and cost at ``state`` (one probability per row)."""
        ra = self.arrays(box)
        return (
            ra.solve("safety", precision=self.precision, policy=probs).at(state),
            ra.solve("cost", precision=self.precision, policy=probs).at(state),
        )

    def template(self):
        """A Storm scheduler of an instantiation (edited into each plan by the lifting layer and at
        the corners), made at the first call and kept: every use sets every state's choice, so
        what it held before changes nothing."""
        if self._template is None:
            mdp = self.built.instantiate(self.built.probe(), valuations=False)
            self._template = self.checker.scheduler(mdp, "min_cost")
        return self._template

    def certify(self, plan: RobustPlan) -> dict:
        """Storm's parameter lifting on the plan's parametric chain over the box (module docstring)."""
        return certify_rows(
            self.built,
            self.checker,
            self.template(),
            plan.local_choices(self.groups),
            plan.box,
            plan.state,
            plan.safety,
            plan.cost,
            stopping=self.stopping,
            precision=self.precision,
        )

    def storm_cross_check(self, box: Box, plan: RobustPlan) -> dict:
        """Storm's interval MDP (entries [lo, hi] over the box, nature robust): its robust Pmax at the
        plan's state must not exceed the value iteration's upper bound of the robust optimum (the
        interval polytope lets nature do at least as much) and, on the twinguard templates (two-branch
        rows), equals it within the precision."""
        t0 = time.perf_counter()
        am, ra = self.am, self.arrays(box)
        a, c = am.entry_range(ra.lo, ra.hi)
        shape = (len(am.indptr) - 1, am.n_states)
        lower = sp.csr_matrix((a, am.indices, am.indptr), shape=shape)
        upper = sp.csr_matrix((c, am.indices, am.indptr), shape=shape)
        init = np.zeros(am.n_states, bool)
        init[plan.state] = True
        imdp = storm.interval_mdp(am.groups, lower, upper, {"goal": am.goal, "crash": am.crash, "init": init})
        values, choices = storm.robust_check(
            imdp, f"Pmax=? [ {self.checker.spec.safety} ]", scheduler=True, precision=self.precision * 1e-2
        )
        v = float(values[plan.state])
        mine = plan.max_safety
        ok = at_most(v, mine.upper)
        return {
            "check": "robust optimum of safety: Storm's interval MDP (robust resolution) vs twinguard's "
            "robust value iteration",
            "storm": v,
            "twinguard": mine.as_dict(),
            "ok": bool(ok),
            "agree_within_precision": bool(abs(v - mine.value) <= 10 * self.precision * max(1e-12, abs(v)) + 1e-12),
            "same_choices": float(np.mean(choices == plan.local_choices(am.groups))) if choices is not None else None,
            "seconds": time.perf_counter() - t0,
        }


def corner_values(
    built, checker: Checker, choices: np.ndarray, box: Box, state: int, *, stopping: bool, template=None
) -> list[dict]:
    """Storm's sound safety and cost of the deterministic scheduler at every corner of the box (its
    induced chain of the MDP instantiated there, from ``state``). ``template``: a Storm scheduler
    of an instantiation to set the choices in (every instantiation numbers states and choices
    alike); without one, Storm's min-cost scheduler at each corner is made for it."""
    out = []
    for q in box.corners():
        mdp = storm.with_initial_state(built.instantiate(q, valuations=False), state)
        base = template if template is not None else checker.scheduler(mdp, "min_cost")
        sched = storm.set_choices(base, choices)
        dtmc = storm.induced(mdp, sched, what="applying the scheduler at a corner of the box")
        out.append(
            {
                "q": q,
                "safety": checker.safety(dtmc, dtmc=True, stopping=stopping).as_dict(),
                "cost": checker.value(dtmc, "dtmc_cost").as_dict(),
            }
        )
    return out


def lifted_bounds(
    built,
    checker: Checker,
    template,
    choices: np.ndarray,
    box: Box,
    state: int,
    *,
    bounds: dict[str, Bounds],
    stopping: bool,
    precision: float,
    against: bool = True,
) -> dict:
    """Parameter lifting proves the value iteration's bounds (``bounds``: safety, cost) for every q
    of the box on the scheduler's parametric chain: against=True proves safety >= lower and cost <=
    upper (the worst case); against=False safety <= upper and cost >= lower (the best case). Returns
    the proven bounds (None: not proven) and the chain's size."""
    chain = storm.parametric_chain(built.model, template, choices, start=state)
    reg = storm.region(built.model, box.parameters)
    engine = storm.engine_for(built)
    spec = checker.spec
    cost_formula = f"{spec.cost}=? [ {spec.finish} ]"
    s, c = bounds["safety"], bounds["cost"]
    if stopping:  # via the probability of crashing first: precise near 1
        u = storm.prove(
            chain,
            f"P=? [ {spec.unsafe} ]",
            built.program,
            reg,
            upper=against,
            bound=(1.0 - s.lower) if against else (1.0 - s.upper),
            precision=precision,
            engine=engine,
        )
        safety = (
            None
            if u is None
            else (
                max(0.0, math.nextafter(1.0 - u, -math.inf)) if against else min(1.0, math.nextafter(1.0 - u, math.inf))
            )
        )
    else:
        safety = storm.prove(
            chain,
            f"P=? [ {spec.safety} ]",
            built.program,
            reg,
            upper=not against,
            bound=s.lower if against else s.upper,
            precision=precision,
            engine=engine,
        )
    cost = None
    if math.isfinite(c.upper if against else c.lower):
        cost = storm.prove(
            chain,
            cost_formula,
            built.program,
            reg,
            upper=against,
            bound=c.upper if against else c.lower,
            precision=precision,
            engine=engine,
        )
    return {"safety": safety, "cost": cost, "chain_states": chain.nr_states, "engine": storm.engine_name(engine)}


def certify_rows(
    built,
    checker: Checker,
    template,
    choices: np.ndarray,
    box: Box,
    state: int,
    vi_safety: Bounds,
    vi_cost: Bounds,
    *,
    stopping: bool,
    precision: float,
) -> dict:
    """The certificate of a deterministic scheduler (local choice per state) over ``box``: the value
    iteration's worst-case bounds proven by parameter lifting, and Storm's values at the corners.
    worst_case_safety = {value, upper: the least safety Storm finds at a corner (attained in B, so an
    upper bound of the minimum), lower: the proven bound}; worst_case_cost likewise. A proven bound
    beyond a value Storm attains is a CertificateError."""
    t0 = time.perf_counter()
    corners = corner_values(built, checker, choices, box, state, stopping=stopping, template=template)
    lifted = lifted_bounds(
        built,
        checker,
        template,
        choices,
        box,
        state,
        bounds={"safety": vi_safety, "cost": vi_cost},
        stopping=stopping,
        precision=precision,
    )
    ws = min(corners, key=lambda k: k["safety"]["value"])["safety"]
    wc = max(corners, key=lambda k: k["cost"]["value"])["cost"]
    s_lower = vi_safety.lower if lifted["safety"] is None else lifted["safety"]
    c_upper = vi_cost.upper if lifted["cost"] is None else lifted["cost"]
    safety = Bounds(ws["value"], min(s_lower, ws["value"]), ws["upper"])
    cost = Bounds(wc["value"], wc["lower"], max(c_upper, wc["value"]))
    ok = at_most(s_lower, ws["upper"]) and at_least(c_upper, wc["lower"]) and at_most(vi_safety.lower, ws["upper"])
    out = {
        "chain_states": lifted["chain_states"],
        "engine": (
            "parameter lifting (stormpy.pars.verify, PLA)"
            if lifted["engine"] == "parameter lifting"
            else "robust parameter lifting (stormpy.pars.verify, ROBUST_PLA: transitions on several parameters)"
        ),
        "worst_case_safety": safety.as_dict(),
        "worst_case_cost": cost.as_dict(),
        "value_iteration": {"safety": vi_safety.as_dict(), "cost": vi_cost.as_dict()},
        "lifting": {"safety": lifted["safety"], "cost": lifted["cost"]},
        "corners": corners,
        "proven": lifted["safety"] is not None and lifted["cost"] is not None,
        "ok": bool(ok),
        "seconds": time.perf_counter() - t0,
    }
    if not ok:
        raise CertificateError(
            f"the robust certificate failed: the proven bounds (safety >= {s_lower!r}, cost <= "
            f"{c_upper!r}) contradict Storm's values at a corner of the box ({ws}, {wc})"
        )
    return out


def verdict(safety: Bounds, threshold: float) -> str:
    """The robust verdict: holds only if the proven worst-case lower bound reaches p."""
    return verdict_of(safety, threshold)
