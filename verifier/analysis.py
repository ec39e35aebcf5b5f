"""Check an instantiated MDP: best achievable safety, minimum expected cost, the min-cost scheduler
and its own values on the induced DTMC, a certificate, and the verdict against the threshold."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import stormpy

from generator.errors import ModelError, UsageError

from . import explicit, storm
from .storm import Bounds

VERDICTS = ("holds", "violated", "inconclusive")


@dataclass(frozen=True)
class Spec:
    """What "safe" and "cost" mean in a model: labels and the reward structure."""

    goal: str = "goal"
    crash: str = "crash"
    reward: str = "cost"
    done: str | None = "done"       # a label for goal | crash; None: use the union of both

    @property
    def safety(self) -> str:
        return f'!"{self.crash}" U "{self.goal}"'

    @property
    def finish(self) -> str:
        return f'F "{self.done}"' if self.done else f'F ("{self.goal}" | "{self.crash}")'

    def formulas(self) -> dict[str, str]:
        r = f'R{{"{self.reward}"}}'
        return {
            "max_safety": f"Pmax=? [ {self.safety} ]",
            "min_cost": f"{r}min=? [ {self.finish} ]",
            "dtmc_safety": f"P=? [ {self.safety} ]",
            "dtmc_cost": f"{r}=? [ {self.finish} ]",
        }


def verdict_of(safety: Bounds, threshold: float) -> str:
    """holds / violated / inconclusive for P >= threshold, from sound bounds."""
    if safety.lower >= threshold:
        return "holds"
    if safety.upper < threshold:
        return "violated"
    return "inconclusive"


def agree(a: Bounds, b: Bounds, rel: float, abs_tol: float = 1e-12) -> bool:
    """Do two bounded values describe the same number (intervals overlap up to a small slack)?"""
    if np.isinf(a.value) or np.isinf(b.value):
        return a.value == b.value
    slack = rel * max(abs(a.value), abs(b.value)) + abs_tol
    return a.lower - slack <= b.upper and b.lower - slack <= a.upper


# Sound bounds need no slack but floating-point rounding; a scheduler extracted by value iteration
# is optimal only up to the solver's precision.
ROUNDING = 1e-9


@dataclass
class Certificate:
    """Independent re-checks of what the MDP check reported; ``ok`` is False on any disagreement."""

    checks: list[dict] = field(default_factory=list)

    def add(self, name: str, reported: Bounds, recomputed: Bounds, ok: bool, how: str) -> None:
        self.checks.append({"check": name, "reported": reported.as_dict(), "recomputed": recomputed.as_dict(),
                            "how": how, "ok": bool(ok)})

    @property
    def ok(self) -> bool:
        return all(c["ok"] for c in self.checks)

    def as_dict(self) -> dict:
        return {"ok": self.ok, "checks": self.checks}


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
        for lab in {spec.goal, spec.crash} | ({spec.done} if spec.done else set()):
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
        return self._value(model, name)

    def _value(self, model, name: str) -> Bounds:
        r = storm.run(stormpy.model_checking, model, self.properties[name], environment=self.env,
                      what=f"checking {self.spec.formulas()[name]}")
        return Bounds.of(r[model.initial_states[0]])

    def _scheduler(self, model, name: str):
        r = storm.run(stormpy.model_checking, model, self.properties[name], environment=self.env,
                      extract_scheduler=True, what=f"computing a scheduler for {self.spec.formulas()[name]}")
        if not r.has_scheduler:
            raise ModelError(f"Storm returned no scheduler for {self.spec.formulas()[name]}")
        return r.get_scheduler()

    def analyse(self, mdp, threshold: float) -> Analysis:
        if not 0.0 <= threshold <= 1.0:
            raise UsageError(f"threshold must be a probability in [0, 1], got {threshold}")
        if len(mdp.initial_states) != 1:
            raise ModelError(f"the model has {len(mdp.initial_states)} initial states; twinguard needs exactly one")
        t = {}
        t0 = time.perf_counter()
        # Storm gives sound bounds only when no scheduler is extracted, so values and schedulers
        # come from separate calls.
        max_safety = self._value(mdp, "max_safety")
        min_cost = self._value(mdp, "min_cost")
        sched = self._scheduler(mdp, "min_cost")
        safest = self._scheduler(mdp, "max_safety")
        t["check"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        induced = storm.run(mdp.apply_scheduler, sched, what="applying the min-cost scheduler")
        safest_induced = storm.run(mdp.apply_scheduler, safest, what="applying the max-safety scheduler")
        sched_safety = self._value(induced, "dtmc_safety")
        sched_cost = self._value(induced, "dtmc_cost")
        safest_safety = self._value(safest_induced, "dtmc_safety")
        cert = Certificate()
        rel = 2 * self.precision
        cert.add("min-cost scheduler attains the minimum cost", min_cost, sched_cost,
                 agree(min_cost, sched_cost, rel), "Storm on the scheduler's induced DTMC vs Storm on the MDP")
        cert.add("max-safety scheduler attains the maximum safety", max_safety, safest_safety,
                 agree(max_safety, safest_safety, rel), "Storm on the scheduler's induced DTMC vs Storm on the MDP")
        recheck = self._independent(induced, ("safety", "cost"))
        recheck_safest = self._independent(safest_induced, ("safety",))
        for label, value, recomputed in (("min-cost scheduler safety", sched_safety, recheck["safety"]),
                                         ("min-cost scheduler cost", sched_cost, recheck["cost"]),
                                         ("max-safety scheduler safety", safest_safety, recheck_safest["safety"])):
            cert.add(label, value, recomputed, agree(value, recomputed, ROUNDING),
                     "scipy sparse solve on the induced DTMC vs Storm's sound bounds")
        t["certify"] = time.perf_counter() - t0
        verdict = verdict_of(sched_safety, threshold)
        return Analysis(max_safety=max_safety, min_cost=min_cost, scheduler_safety=sched_safety,
                        scheduler_cost=sched_cost, safest_scheduler_safety=safest_safety, threshold=threshold,
                        verdict=verdict, certificate=cert, scheduler=sched, induced=induced,
                        safest_induced=safest_induced, timings=t, safest=safest)

    def _independent(self, dtmc, what: tuple[str, ...]) -> dict[str, Bounds]:
        """Safety and/or cost of a DTMC, recomputed with scipy from its exported matrix."""
        s = self.spec
        labels = (s.goal, s.crash) + ((s.done,) if s.done else ())
        ex = explicit.export(dtmc, rewards=(s.reward,), labels=labels)
        init = int(np.flatnonzero(ex.initial)[0])
        goal, crash = ex.labels[s.goal], ex.labels[s.crash]
        out = {}
        if "safety" in what:
            out["safety"] = float(explicit.reach_probability(ex.matrix, goal, crash)[init])
        if "cost" in what:
            done = ex.labels[s.done] if s.done else (goal | crash)
            out["cost"] = float(explicit.expected_reward(ex.matrix, ex.rewards[s.reward], done)[init])
        return {k: Bounds(v, v, v) for k, v in out.items()}
