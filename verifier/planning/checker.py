"""Check an instantiated MDP: the best achievable safety, the minimum expected cost, the min-cost
and the max-safety schedulers with their own values on the induced chains, a certificate, and the
verdict against the threshold."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from verifier import storm
from verifier.core.bounds import Bounds, verdict_of
from verifier.core.errors import ModelError, UsageError

from . import solve
from .certificate import ROUNDING, Certificate, agree
from .spec import Spec


@dataclass
class Analysis:
    max_safety: Bounds
    min_cost: Bounds
    scheduler_safety: Bounds
    scheduler_cost: Bounds
    safest_scheduler_safety: Bounds
    threshold: float
    verdict: str
    certificate: Certificate
    scheduler: object                  # Storm scheduler (min cost)
    induced: object                    # its induced DTMC (reachable part)
    safest_induced: object
    timings: dict
    safest: object = None              # Storm scheduler (max safety)

    @property
    def feasible(self) -> bool:
        return self.max_safety.upper >= self.threshold

    def results(self) -> dict:
        return {"max_safety": self.max_safety.as_dict(), "min_cost": self.min_cost.as_dict(),
                "scheduler_safety": self.scheduler_safety.as_dict(),
                "scheduler_cost": self.scheduler_cost.as_dict(),
                "safest_scheduler_safety": self.safest_scheduler_safety.as_dict()}


class Checker:
    """Properties parsed once per built model; :meth:`analyse` runs on each instantiation."""

    def __init__(self, program, spec: Spec = Spec(), precision: float = 1e-6):
        if not 0 < precision < 1:
            raise UsageError(f"precision must be in (0, 1), got {precision}")
        self.spec = spec
        self.precision = precision
        for lab in dict.fromkeys(spec.labels):
            if not program.has_label(lab):
                raise ModelError(f"the model has no label \"{lab}\"",
                                 hint="name the model's labels with --goal-label / --crash-label")
        if not program.has_reward_model(spec.reward):
            raise ModelError(f"the model has no reward structure \"{spec.reward}\"",
                             hint="name it with --reward")
        self.properties = {k: storm.parse_property(v, program) for k, v in spec.formulas().items()}
        self.env = storm.sound_environment(precision)

    def value(self, model, name: str) -> Bounds:
        """A named property (max_safety, min_cost, dtmc_safety, dtmc_cost) at the initial state."""
        return storm.value(model, self.properties[name], self.env,
                           what=f"checking {self.spec.formulas()[name]}")

    def scheduler(self, model, name: str):
        """The scheduler Storm computes for a named property (max_safety, min_cost)."""
        return storm.scheduler(model, self.properties[name], self.env,
                               what=f"computing a scheduler for {self.spec.formulas()[name]}")

    def analyse(self, mdp, threshold: float) -> Analysis:
        if not 0.0 <= threshold <= 1.0:
            raise UsageError(f"threshold must be a probability in [0, 1], got {threshold}")
        if len(mdp.initial_states) != 1:
            raise ModelError(f"the model has {len(mdp.initial_states)} initial states; twinguard needs exactly one")
        t = {}
        t0 = time.perf_counter()
        # Storm gives sound bounds only when no scheduler is extracted, so values and schedulers
        # come from separate calls.
        max_safety = self.value(mdp, "max_safety")
        min_cost = self.value(mdp, "min_cost")
        sched = self.scheduler(mdp, "min_cost")
        safest = self.scheduler(mdp, "max_safety")
        t["check"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        induced = storm.induced(mdp, sched, what="applying the min-cost scheduler")
        safest_induced = storm.induced(mdp, safest, what="applying the max-safety scheduler")
        sched_safety = self.value(induced, "dtmc_safety")
        sched_cost = self.value(induced, "dtmc_cost")
        safest_safety = self.value(safest_induced, "dtmc_safety")
        cert = Certificate()
        rel = 2 * self.precision
        cert.add("min-cost scheduler attains the minimum cost", min_cost, sched_cost,
                 agree(min_cost, sched_cost, rel), "Storm on the scheduler's induced DTMC vs Storm on the MDP")
        cert.add("max-safety scheduler attains the maximum safety", max_safety, safest_safety,
                 agree(max_safety, safest_safety, rel), "Storm on the scheduler's induced DTMC vs Storm on the MDP")
        recheck = self.independent(induced, ("safety", "cost"))
        recheck_safest = self.independent(safest_induced, ("safety",))
        for label, value, recomputed in (("min-cost scheduler safety", sched_safety, recheck["safety"]),
                                         ("min-cost scheduler cost", sched_cost, recheck["cost"]),
                                         ("max-safety scheduler safety", safest_safety, recheck_safest["safety"])):
            cert.add(label, value, recomputed, agree(value, recomputed, ROUNDING),
                     "scipy sparse solve on the induced DTMC vs Storm's sound bounds")
        t["certify"] = time.perf_counter() - t0
        return Analysis(max_safety=max_safety, min_cost=min_cost, scheduler_safety=sched_safety,
                        scheduler_cost=sched_cost, safest_scheduler_safety=safest_safety, threshold=threshold,
                        verdict=verdict_of(sched_safety, threshold), certificate=cert, scheduler=sched,
                        induced=induced, safest_induced=safest_induced, timings=t, safest=safest)

    def independent(self, dtmc, what: tuple[str, ...]) -> dict[str, Bounds]:
        """Safety and/or cost of a DTMC, recomputed with scipy from its exported matrix."""
        s = self.spec
        ex = storm.export_arrays(dtmc, rewards=(s.reward,), labels=s.labels)
        init = int(np.flatnonzero(ex.initial)[0])
        goal, crash = ex.labels[s.goal], ex.labels[s.crash]
        out = {}
        if "safety" in what:
            out["safety"] = float(solve.reach_probability(ex.matrix, goal, crash)[init])
        if "cost" in what:
            done = ex.labels[s.done] if s.done else (goal | crash)
            out["cost"] = float(solve.expected_reward(ex.matrix, ex.rewards[s.reward], done)[init])
        return {k: Bounds.exact(v) for k, v in out.items()}
