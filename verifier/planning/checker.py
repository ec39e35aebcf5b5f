"""Check an instantiated MDP: the best achievable safety, the minimum expected cost, the min-cost
and the max-safety schedulers with their own values on the induced chains, a certificate, and the
verdict against the threshold.

Safety near 1. On a model where every scheduler reaches goal or crash almost surely (checked by
Storm's graph analysis), safety = 1 - P[!goal U (crash & !goal)], and Storm computes that small
complement to its relative precision: computed directly, a safety of 1 - 1e-18 and one of
1 - 1e-6 are the same number at a relative precision of 1e-6, so the "safest" scheduler Storm
extracts can be the less safe one, and the sound upper bound of Pmax converges only as fast as the
damage probability drains the mass (hours for q = 1e-9). Other models are checked directly."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds, verdict_of
from twinguard.verifier.core.errors import ModelError, UsageError
from twinguard.verifier.core.options import DEFAULT_METHOD
from twinguard.verifier.core.tolerances import NEAR_ONE, ROUNDING

from . import solve
from .certificate import Certificate, agree
from .spec import Spec


def complement(b: Bounds) -> Bounds:
    """1 - b as a probability, with its bounds rounded outwards (and kept in [0, 1])."""
    lo = max(0.0, math.nextafter(1.0 - b.upper, -math.inf))
    hi = min(1.0, math.nextafter(1.0 - b.lower, math.inf))
    return Bounds(min(max(1.0 - b.value, lo), hi), lo, hi)


def probability(b: Bounds) -> Bounds:
    """Bounds of a probability kept in [0, 1]."""
    return Bounds(b.value, max(0.0, b.lower), min(1.0, b.upper))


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
    scheduler: object  # Storm scheduler (min cost)
    induced: object  # its induced DTMC (reachable part)
    safest_induced: object
    timings: dict
    safest: object = None  # Storm scheduler (max safety)
    stopping: bool = False  # safety computed as the complement (see the module docstring)
    exact: dict[str, str] | None = None  # verify --exact: each value's fraction (planning.exact)

    @property
    def feasible(self) -> bool:
        if self.exact is not None:
            return Fraction(self.exact["max_safety"]) >= Fraction(self.threshold)
        return self.max_safety.upper >= self.threshold

    def results(self) -> dict:
        out: dict = {
            "max_safety": self.max_safety.as_dict(),
            "min_cost": self.min_cost.as_dict(),
            "scheduler_safety": self.scheduler_safety.as_dict(),
            "scheduler_cost": self.scheduler_cost.as_dict(),
            "safest_scheduler_safety": self.safest_scheduler_safety.as_dict(),
            "stopping": self.stopping,
        }
        for key, text in (self.exact or {}).items():
            out[key]["exact"] = text
        return out


class Checker:
    """Properties parsed once per built model; :meth:`analyse` runs on each instantiation."""

    def __init__(
        self,
        program: storm.Program,
        spec: Spec = Spec(),  # noqa: B008 -- Spec is frozen
        precision: float = 1e-6,
        method: str = DEFAULT_METHOD,
    ) -> None:
        if not 0 < precision < 1:
            raise UsageError(f"precision must be in (0, 1), got {precision}")
        self.spec = spec
        self.precision = precision
        for lab in dict.fromkeys(spec.labels):
            if not program.has_label(lab):
                raise ModelError(
                    f"the model has no label \"{lab}\"",
                    hint="name the model's labels with --goal-label / --crash-label",
                )
        if not program.has_reward_model(spec.reward):
            raise ModelError(f"the model has no reward structure \"{spec.reward}\"", hint="name it with --reward")
        self.properties = {k: storm.parse_property(v, program) for k, v in spec.formulas().items()}
        self.method = method
        self.env = storm.sound_environment(precision, method)

    def value(self, model: storm.Model, name: str) -> Bounds:
        """A named property (max_safety, min_cost, dtmc_safety, dtmc_cost) at the initial state."""
        return storm.value(model, self.properties[name], self.env, what=f"checking {self.spec.formulas()[name]}")

    def scheduler(self, model: storm.Model, name: str) -> storm.Scheduler:
        """The scheduler Storm computes for a named property (max_safety, min_cost)."""
        return storm.scheduler(
            model, self.properties[name], self.env, what=f"computing a scheduler for {self.spec.formulas()[name]}"
        )

    def stops(self, mdp: storm.Model) -> bool:
        """Does every scheduler reach goal or crash almost surely from the initial state? (A graph
        property: the same for every valuation strictly inside (0, 1).)"""
        return storm.holds(mdp, self.properties["stops"], what="checking that every scheduler ends")

    def safety(self, model: storm.Model, *, dtmc: bool, stopping: bool) -> Bounds:
        """The best achievable safety of an MDP, or the safety of a DTMC, with sound bounds. A
        safety of 1 is exact when Storm's graph analysis proves it (a probability-1 property is
        qualitative), and then no rounding is added: "almost surely safe" can hold."""
        if stopping:
            b = complement(self.value(model, "dtmc_unsafe" if dtmc else "min_unsafe"))
        else:
            b = probability(self.value(model, "dtmc_safety" if dtmc else "max_safety"))
        if (
            b.upper >= 1.0
            and b.value >= 1.0 - NEAR_ONE
            and storm.holds(
                model, self.properties["dtmc_surely_safe" if dtmc else "surely_safe"], what="checking safety = 1"
            )
        ):
            return Bounds.exact(1.0)
        return b

    def analyse(self, mdp: storm.Model, threshold: float, *, stopping: bool | None = None) -> Analysis:
        """The checks, schedulers and certificate at the MDP's initial state; ``stopping``: the
        result of :meth:`stops` when the caller knows it (the monitor computes it once)."""
        if not 0.0 <= threshold <= 1.0:
            raise UsageError(f"threshold must be a probability in [0, 1], got {threshold}")
        storm.initial_state(mdp, what="the safety analysis")
        t = {}
        t0 = time.perf_counter()
        if stopping is None:
            stopping = self.stops(mdp)
        # Storm gives sound bounds only when no scheduler is extracted, so values and schedulers
        # come from separate calls.
        max_safety = self.safety(mdp, dtmc=False, stopping=stopping)
        min_cost = self.value(mdp, "min_cost")
        sched = self.scheduler(mdp, "min_cost")
        safest = self.scheduler(mdp, "min_unsafe" if stopping else "max_safety")
        t["check"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        induced = storm.induced(mdp, sched, what="applying the min-cost scheduler")
        safest_induced = storm.induced(mdp, safest, what="applying the max-safety scheduler")
        sched_safety = self.safety(induced, dtmc=True, stopping=stopping)
        sched_cost = self.value(induced, "dtmc_cost")
        safest_safety = self.safety(safest_induced, dtmc=True, stopping=stopping)
        cert = self._certificate(min_cost, max_safety, sched_safety, sched_cost, safest_safety, induced, safest_induced)
        t["certify"] = time.perf_counter() - t0
        return Analysis(
            max_safety=max_safety,
            min_cost=min_cost,
            scheduler_safety=sched_safety,
            scheduler_cost=sched_cost,
            safest_scheduler_safety=safest_safety,
            threshold=threshold,
            verdict=verdict_of(sched_safety, threshold),
            certificate=cert,
            scheduler=sched,
            induced=induced,
            safest_induced=safest_induced,
            timings=t,
            safest=safest,
            stopping=stopping,
        )

    def _certificate(
        self, min_cost, max_safety, sched_safety, sched_cost, safest_safety, induced, safest_induced
    ) -> Certificate:
        cert = Certificate()
        rel = 2 * self.precision
        cert.add(
            "min-cost scheduler attains the minimum cost",
            min_cost,
            sched_cost,
            agree(min_cost, sched_cost, rel),
            "Storm on the scheduler's induced DTMC vs Storm on the MDP",
        )
        cert.add(
            "max-safety scheduler attains the maximum safety",
            max_safety,
            safest_safety,
            agree(max_safety, safest_safety, rel),
            "Storm on the scheduler's induced DTMC vs Storm on the MDP",
        )
        recheck = self.independent(induced, ("safety", "cost"))
        recheck_safest = self.independent(safest_induced, ("safety",))
        for label, value, recomputed in (
            ("min-cost scheduler safety", sched_safety, recheck["safety"]),
            ("min-cost scheduler cost", sched_cost, recheck["cost"]),
            ("max-safety scheduler safety", safest_safety, recheck_safest["safety"]),
        ):
            cert.add(
                label,
                value,
                recomputed,
                agree(value, recomputed, ROUNDING),
                "scipy sparse solve on the induced DTMC vs Storm's sound bounds",
            )
        return cert

    def independent(self, dtmc: storm.Model, what: tuple[str, ...]) -> dict[str, Bounds]:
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
