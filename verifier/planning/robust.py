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
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.tolerances import TIE, at_most

from ._robust_box import Box
from ._robust_chain import Terms, terms_of
from ._robust_step import ChainEvaluation, Warm, combine, evaluate_on_chain
from ._robust_step import corner_values as chain_corner_values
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
    proof: ChainEvaluation | None = None  # on_chain: the evaluation on the plan's chain (certified)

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
        # the structures restricted to the last two sets of states ahead (they change only when
        # something irreversible happens), each with its levels' split entries kept
        self._restricted: dict[bytes, Structure] = {}
        self._template = None
        # the last box's arrays and robust safety optimum: a step that plans the cheap policy and
        # then the safest one over the same box solves the safety optimum once (a pure function
        # of the box, so keeping it changes no number)
        self._last: tuple[tuple, RobustArrays, Robust] | None = None
        self._terms: Terms | None = None
        # nature's corners of the last chain evaluations (the next ones' start; off: cold starts)
        self.warm = Warm(self.am.n_states, enabled=False)
        # the monitor's robust steps evaluate and certify their plans on the plan's chain (False:
        # the value iteration, parameter lifting and Storm's corners, as before; for comparisons)
        self.on_chain = True
        # the monitor's robust steps run the value iteration on the states ahead of the current
        # state only (False: on the whole model, as before; for comparisons)
        self.on_ahead = True

    def set_warm(self, enabled: bool) -> None:
        """Start each chain evaluation's policy iteration from nature's corners of the last one (on),
        or from the first corner (off, the default); either way nothing of the last is kept."""
        self.warm = Warm(self.am.n_states, enabled=enabled)

    @property
    def groups(self) -> np.ndarray:
        return self.am.groups

    def arrays(self, box: Box, ahead: np.ndarray | None = None) -> RobustArrays:
        """The box's arrays on the whole model, or on the states ``ahead`` only (:meth:`structure_of`)."""
        return RobustArrays(self.am, box, self.structure_of(ahead))

    def structure_of(self, ahead: np.ndarray | None) -> Structure:
        """The graph levels on the states ``ahead`` (bool[states], closed under successors up to
        done states: :meth:`twinguard.verifier.planning.engine.Engine.ahead`), or on every state
        (None); the last two restricted ones are kept."""
        if ahead is None:
            return self.structure
        key = np.asarray(ahead, dtype=bool).tobytes()
        got = self._restricted.get(key)
        if got is None:
            if len(self._restricted) >= 2:
                self._restricted.pop(next(iter(self._restricted)))
            got = self._restricted[key] = self.structure.restricted(np.asarray(ahead, dtype=bool))
        return got

    def plan(
        self,
        box: Box,
        *,
        mode: str = "penalty",
        state: int | None = None,
        on_chain: bool = False,
        ahead: np.ndarray | None = None,
    ) -> RobustPlan:
        """The robust plan over ``box`` from ``state``; ``on_chain``: its worst case evaluated on its
        own chain and certified inductively (:meth:`evaluate_on_chain`), the value iteration only
        where that certificate does not pass. ``ahead``: the states ahead of ``state`` (bool[states];
        None: the whole model), the only ones the value iteration sweeps -- the plan's rows and
        bounds at the other states are not computed (its rows there: each state's first)."""
        s = storm.initial_state(self.built.model, what="robust planning") if state is None else int(state)
        if ahead is not None and not ahead[s]:
            raise ValueError(f"state {s} is not among the states ahead it was given")
        t: dict[str, float] = {}
        t0 = time.perf_counter()
        ra, safest = self._safety_optimum(box, ahead)
        t["robust_safety"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        # only the rows of the cost optimum are kept: its upper bounds are not sought on_chain
        # (the plan's own worst case is evaluated afterwards; the rows come from the lower iterates)
        up = not on_chain
        if mode == "penalty":
            rows, objective = ra.solve("cost", precision=self.precision, seek_upper=up).rows, "min_worst_case_cost"
        else:
            allowed = ra.near_optimal_rows(safest.lower, TIE)
            rows = ra.solve("cost", precision=self.precision, allowed=allowed, seek_upper=up).rows
            objective = "max_worst_case_safety"
        t["robust_cost"] = time.perf_counter() - t0
        assert rows is not None  # an optimum (no policy given) has its rows
        t0 = time.perf_counter()
        proof = self.evaluate_on_chain(box, rows, s) if on_chain else None
        if proof is not None and proof.proven:
            assert proof.safety is not None and proof.cost is not None
            safety, cost = proof.safety, proof.cost
        else:  # the value iteration over the whole model (every plan without on_chain)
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
            proof=proof,
        )

    def evaluate_on_chain(self, box: Box, rows: np.ndarray, state: int) -> ChainEvaluation:
        """The plan's worst case over ``box`` on its chain from ``state``, certified inductively
        (twinguard.verifier.planning._robust_step)."""
        if self._terms is None:
            self._terms = terms_of(self.am)
        return evaluate_on_chain(self.am, self._terms, box, rows, state, precision=self.precision, warm=self.warm)

    def certify_step(self, plan: RobustPlan) -> dict:
        """:meth:`certify` without Storm where twinguard's own certificates hold: the inductive
        certificate of the plan's chain evaluation proves its worst-case bounds (parameter lifting
        runs only where it did not pass), and the engine's certified evaluation of the chain at
        the box's corners gives the attained side. ``certificate`` says which proof stands."""
        proof = plan.proof
        if proof is None or not proof.proven:
            out = self.certify(plan)
            out["certificate"] = "lifting"
            return out
        t0 = time.perf_counter()
        corners = chain_corner_values(self.am, proof.chain, plan.box)
        out = combine(
            corners,
            {"safety": plan.safety.lower, "cost": plan.cost.upper},
            plan.safety,
            plan.cost,
            engine="inductive certificate over the box on the plan's chain (twinguard), corners by the engine",
            chain_states=proof.chain.size,
            source="the engine's values",
        )
        out["seconds"] = time.perf_counter() - t0
        out["certificate"] = "inductive"
        return out

    def _safety_optimum(self, box: Box, ahead: np.ndarray | None = None) -> tuple[RobustArrays, Robust]:
        """The box's arrays and its robust safety optimum (on the states ``ahead``), kept for the
        last box and states ahead."""
        structure = self.structure_of(ahead)
        key = (tuple((name, box.lo(name), box.hi(name)) for name in sorted(box.names)), id(structure))
        if self._last is None or self._last[0] != key or self._last[1].structure is not structure:
            ra = RobustArrays(self.am, box, structure)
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
    engine = (
        "parameter lifting (stormpy.pars.verify, PLA)"
        if lifted["engine"] == "parameter lifting"
        else "robust parameter lifting (stormpy.pars.verify, ROBUST_PLA: transitions on several parameters)"
    )
    out = combine(
        corners,
        lifted,
        vi_safety,
        vi_cost,
        engine=engine,
        chain_states=lifted["chain_states"],
        source="Storm's values",
    )
    out["seconds"] = time.perf_counter() - t0
    return out


def verdict(safety: Bounds, threshold: float) -> str:
    """The robust verdict: holds only if the proven worst-case lower bound reaches p."""
    return verdict_of(safety, threshold)
