"""The mission loop (the paper, sections 3 and 4.4-4.5): fly the mission one manoeuvre at a time,
learn the damage probabilities from what happens, and re-verify the plan after every step.

One step, from the mission's current state s with the manoeuvre a just decided:

    observe (s, a, s')  ->  Bernoulli trials of a's manoeuvre class (did a panel advance?)
    -> conjugate Beta update -> risk estimate -> instantiate the parametric MDP (built once)
    -> make s' its initial state -> check Pmax / min cost / schedulers -> certificate -> decide a'

Trials. A manoeuvre advances panel 1 with probability q and then panel 2 with the same q (the
model's two sub-steps), so a step is one trial for panel 1 and one for panel 2 -- unless the step
ended in a crash before panel 2's sub-step (the model stops there: a crash with z2 unchanged), in
which case panel 2 was not tried. A trial is y = z' - z in {0, 1}; the posterior of the flown
class goes from Be(a, b) to Be(a + y, b + 1 - y), one trial at a time, panel 1 first. With
state-dependent damage (a scenario's bands or growth, issue 17) a panel's trial goes to the
parameter of the band its level was in before the step (``trial_parameters`` in the log), with a
growth law's factor (``trial_factors``); a band never visited keeps its prior.

The log is append-only JSON lines, flushed and fsynced after every record: a header, one record
per step (t = 0 is the plan under the prior), and a summary. A run killed at any point resumes
from its log (``resume=True``) and produces the same records as an uninterrupted run: the
simulation draws the randomness of step t from ``SeedSequence([seed, t])``, so nothing but the
log is needed to continue. Wall-clock fields (``twinguard.verifier.core.missionlog.VOLATILE``) are the only
difference.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from twinguard.verifier import storm
from twinguard.verifier.core import schemas
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.files import write_bytes
from twinguard.verifier.core.locks import hold
from twinguard.verifier.core.missionlog import has_complete_line
from twinguard.verifier.core.options import ROBUST
from twinguard.verifier.core.runs import now, version
from twinguard.verifier.planning import schedulers
from twinguard.verifier.planning.engine import Solution

from .explained import StepExplainer, clear_earlier_outputs
from .learning import Learner, estimates_of, learning_rules, priors_of
from .log_writer import MissionLog, scenario_digest
from .mission_state import DECIDE, PILOT, SENSE, SIM, MissionState, rng_for
from .model import MissionModel
from .observe import observation
from .pilots import PilotFunction, pilot_for
from .plan import Plan, plan_at
from .resume import replan, replay
from .sensed import sensed_step, strain_twin
from .settings import MissionSettings
from .shield import Shield, flown_action
from .stream import Stream, check_source, next_line
from .streamed import skip_logged, transition_of
from .summary import summary as mission_summary


class Mission:
    """One mission over a :class:`MissionModel`; :meth:`run` writes its log and returns the summary."""

    def __init__(
        self,
        mm: MissionModel,
        settings: MissionSettings,
        log_path: Path,
        progress: Callable[[dict], None] | None = None,
        policy_maps: bool = False,
        durable: bool = True,
        pilot: PilotFunction | None = None,
        explain_steps: bool = False,
    ) -> None:
        self.mm, self.settings, self.log_path = mm, settings, Path(log_path)
        self.durable = durable  # fsync every record (False: a scratch log, see MissionLog)
        self.progress = progress
        self.notes: list[str] = []
        self.shield: Shield | None = None  # with a pilot: the shield decides what is flown (.shield)
        if settings.pilot is not None or pilot is not None:
            seed = settings.pilot_seed if settings.pilot_seed is not None else settings.seed
            self.shield = Shield(
                mm, settings, pilot_for(settings.pilot or "", pilot), lambda t: rng_for(seed, t, PILOT), self.notes
            )
        self.policy_maps = policy_maps  # write policy_t0.json / policy_final.json beside the log
        # explanation-tN.json beside the log for every planned step (monitor --explain-steps)
        self.explainer = StepExplainer(self.log_path.parent, settings.precision, self.notes) if explain_steps else None
        self.last_plan: tuple[int, Plan | None] | None = None  # (t, its plan: None at a step that planned none)
        self.previous: tuple[Solution, float | None] | None = None  # the engine's (solution, logged gap) before
        self.speculating = False  # the engine solves the likely next estimate ahead (run)

    def write_policy_map(self, plan: Plan | None, name: str, t: int) -> None:
        if not self.policy_maps or plan is None:
            return
        path = self.log_path.parent / name
        if plan.rows is not None:  # the engine: the policy flown at that step
            schedulers.export_policy_rows(
                plan.rows,
                self.mm.action_names,
                self.mm.built,
                self.mm.init if plan.state is None else plan.state,  # the map is the policy from there
                path,
                objective=f"{plan.record['plan']['policy']} at t={t}",
                only=plan.ahead,
            )
        else:
            assert plan.analysis is not None  # the storm planner's plan keeps its analysis
            schedulers.export_policy_map(
                plan.mdp, plan.analysis.scheduler, self.mm.built, path, objective=f"min_cost at t={t}"
            )

    # -- one record --
    def plan_record(
        self,
        t: int,
        s: int,
        posteriors: dict,
        observation: dict | None,
        cumulative: float,
        timings: dict,
        twin_rec: dict | None = None,
        learner: Learner | None = None,
    ) -> tuple[dict, Plan | None]:
        mm = self.mm
        status = mm.status(s)
        t0 = time.perf_counter()
        est = estimates_of(posteriors, self.settings, mm.caps)
        timings["estimate"] = time.perf_counter() - t0
        plan = None
        rec: dict[str, Any] = {
            "kind": "step",
            "t": t,
            "time": now(),
            "state": mm.valuation(s),
            "status": status,
            "observation": observation,
            "posteriors": {k: d.as_dict() for k, d in posteriors.items()},
            "estimates": est,
            "cumulative_cost": cumulative,
        }
        if twin_rec is not None:
            rec["twin"] = twin_rec
        if status == "flying" and t >= self.settings.steps:
            rec["status"] = status = "steps_exhausted"
        if status == "flying":
            previous, previous_gap = self.previous or (None, None)
            plan = plan_at(
                mm,
                s,
                est,
                self.settings,
                rng_for(self.settings.seed, t, DECIDE),
                previous,
                previous_gap,
                posteriors=posteriors,
                speculate=self._speculator(s, learner, t, est),
            )
            self.previous = (plan.solution, plan.record["plan"]["gap"]) if plan.solution is not None else None
            p = dict(plan.record["plan"])
            alert = p.pop("alert")
            rec["plan"] = p
            timings.update(plan.record["timings"])
            rec["decision"] = {"action": mm.action_names[plan.choice], "policy": p["policy"]}
            if plan.distribution and len(plan.distribution) > 1:
                rec["decision"]["distribution"] = plan.distribution
            rec["alert"] = alert
        else:
            rec.update(plan=None, decision=None, alert=None)
        if self.shield is not None:
            self.shield.step(rec, s, timings)
        rec["timings"] = timings
        return rec, plan

    def _speculator(self, s: int, learner: Learner | None, t: int, est: dict) -> Callable[[int], None] | None:
        """The engine's head start on step t + 1: told the manoeuvre decided at s, it starts the
        solve at the estimates the mission reaches if that manoeuvre does no damage (the likely
        outcome) on a helper process. Only the time of step t + 1 depends on the guess: a solve is
        the same whoever computes it, and a wrong guess is computed again. Off with the strain
        twin (whose update is not the simulated one) and without the engine's fast path."""
        if not self.speculating or learner is None or t + 1 >= self.settings.steps:
            return None
        mm = self.mm

        def start(choice: int) -> None:
            try:
                nxt = mm.quiet_outcome(s, choice)
                if nxt is not None:
                    obs = observation(mm, s, choice, nxt, None, est)
                    mm.engine.prefetch(estimates_of(learner.after(obs), self.settings, mm.caps), nxt)
            except Exception:
                return

        return start

    def _observation(
        self, s: int, choice: int, s_next: int, planned: str | None, estimates: dict | None = None
    ) -> dict:
        """The observation record of a step (:func:`.observe.observation`)."""
        return observation(self.mm, s, choice, s_next, planned, estimates)

    def _replan(self, steps: list[dict], i: int, learner: Learner | None = None) -> Plan | None:
        """Plan step ``steps[i]`` of the log again and check it against its record (:func:`.resume.replan`)."""
        return replan(self, steps, i, learner)

    # -- the loop --
    def run(self, *, resume: bool = False, header_extra: dict | None = None) -> dict:
        """Fly (or resume) the mission, holding the log's folder for the whole run: a second
        writer, another process, is refused naming this one (twinguard.verifier.core.locks)."""
        with hold(self.log_path.parent):
            return self._run(resume=resume, header_extra=header_extra)

    def _run(self, *, resume: bool, header_extra: dict | None) -> dict:
        mm, st = self.mm, self.settings
        sensing = strain_twin(self.mm, self.settings, self.log_path.parent if self.policy_maps else None)
        # the head start needs an engine whose solves a helper can compute ahead (Storm's values):
        # a certifying engine's solves are not prefetched, so their guess is not computed at all
        self.speculating = (
            sensing is None
            and st.planner == "engine"
            and st.fast_path
            and st.estimator != ROBUST
            and not mm.engine.certifying
        )
        priors = priors_of(mm.scenario, mm.parameters)
        state = MissionState(posteriors=dict(priors), learner=Learner(priors), s=mm.init, s_phys=mm.init)
        if resume and self.log_path.exists() and not has_complete_line(self.log_path):
            # killed while writing the header: nothing was logged yet
            write_bytes(self.log_path, b"")
            self.notes.append(f"{self.log_path} held only a cut-short header: starting the mission afresh")
        if resume and self.log_path.exists() and self.log_path.stat().st_size > 0:
            done = replay(self, state, sensing)
            if done is not None:
                return done
            log = MissionLog(self.log_path, state.last_hash, durable=self.durable)
        else:
            check_source(None if st.simulated else st.observations)  # before the header
            log = self._start(resume, header_extra)
        stream = None
        try:
            if not st.simulated and st.observations is None:
                raise UsageError("a mission that is not simulated reads its observations: give --observations")
            stream = None if st.simulated or st.observations is None else Stream(st.observations)
            feed = iter(stream) if stream else None
            if stream:
                skip_logged(feed, stream, state.observations)
            truth = mm.truth(dict(st.true_q or {})) if stream is None else None

            def emit(rec: dict) -> None:
                log.write(rec)
                state.last = rec
                state.alerts += rec["alert"] is not None
                if self.progress:
                    self.progress(rec)
                if self.explainer is not None and rec["t"] > 0:  # t = 0: after its policy map (_first)
                    self.explainer.step(rec)

            if not state.steps:
                self._first(state, sensing, emit)
            while state.decision is not None:
                if not self._step(state, sensing, truth, stream, feed, emit):
                    return {"kind": "pending", "t": state.t - 1}
            if stream is not None and feed is not None:
                extra = sum(1 for _ in feed)
                if extra:
                    self.notes.append(
                        f"the mission ended at step {state.t}; {extra} more line(s) of {stream.name} were not used"
                    )
            if self.last_plan is not None:
                self.write_policy_map(self.last_plan[1], "policy_final.json", self.last_plan[0])
                if self.explainer is not None:  # its policy may now come from policy_final.json
                    self.explainer.again()
            assert state.first is not None and state.last is not None  # t = 0 is always logged
            summ = mission_summary(mm.scenario, st, state.first, state.last, state.posteriors, state.alerts)
            log.write(summ)
            return summ
        finally:
            log.close()
            if stream:
                stream.close()
            if self.shield is not None:
                self.shield.close()

    def _start(self, resume: bool, header_extra: dict | None) -> MissionLog:
        """A new log with its header."""
        mm = self.mm
        if resume:
            self.notes.append(f"{self.log_path} does not exist yet: starting the mission")
        elif self.log_path.exists() and self.log_path.stat().st_size > 0:
            raise UsageError(
                f"{self.log_path} already holds a mission log",
                hint="pass --resume to continue it, or choose another --log",
            )
        if self.policy_maps or self.explainer is not None:  # the folder is this mission's run folder
            gone = clear_earlier_outputs(self.log_path.parent)
            if gone:
                self.notes.append(f"removed {', '.join(gone)}: an earlier mission's, beside a log that is no more")
        log = MissionLog(self.log_path, durable=self.durable)
        log.write(
            {
                "kind": "header",
                "schema": schemas.MISSION_LOG,
                "created": now(),
                "scenario": {
                    "name": mm.scenario.name,
                    "path": mm.scenario.path,
                    "sha256": scenario_digest(mm.scenario),
                },
                "settings": self.settings.to_dict(),
                "model": mm.size,
                "variables": mm.variables,
                "parameters": mm.parameters,
                "versions": {"twinguard": version(), **storm.versions()},
                "scenario_context": mm.scenario.report_context(),
                "priors": {k: d.as_dict() for k, d in priors_of(mm.scenario, mm.parameters).items()},
                "model_sha256": mm.model_sha256,
                "learning": learning_rules(mm, self.settings),
                **({"twin": mm.twin.to_data()} if mm.twin is not None else {}),
                **(header_extra or {}),
            }
        )
        return log

    def _first(self, state: MissionState, sensing, emit) -> None:
        """t = 0: the plan under the prior."""
        twin0 = None
        if sensing is not None and self.mm.template is not None:  # sensing: a scenario's wing
            z = dict(zip(("z1", "z2"), self.mm.template.damage.initial))
            # t = 0: the twin is calibrated, its digital state is the known initial damage
            twin0 = {
                "truth": z,
                "estimate": dict(z),
                "filtered_mean": [float(v) for v in z.values()],
                "filtered_map": dict(z),
            }
        rec, plan = self.plan_record(0, state.s, state.posteriors, None, 0.0, {}, twin0, state.learner)
        emit(rec)
        state.first = rec
        state.decision = flown_action(rec)
        self.write_policy_map(plan, "policy_t0.json", 0)
        self.last_plan = (0, plan)
        if self.explainer is not None:
            self.explainer.step(rec)

    def _step(self, state: MissionState, sensing, truth, stream: Stream | None, feed, emit) -> bool:
        """Fly the decided manoeuvre, observe, learn, re-plan; False when the stream has run dry."""
        mm, st = self.mm, self.settings
        state.t += 1
        t = state.t
        timings: dict[str, float] = {}
        decision = state.decision
        assert decision is not None  # a step is flown only once a manoeuvre is decided
        t0 = time.perf_counter()
        choice = mm.choices(state.s)[decision]
        twin_rec = None
        if sensing is not None:
            state.s_phys, s_next, obs, twin_rec = sensed_step(
                mm,
                sensing,
                state.s,
                state.s_phys,
                decision,
                truth,
                state.posteriors,
                rng_for(st.seed, t, SIM),
                rng_for(st.seed, t, SENSE),
            )
        else:
            if stream is None:
                s_next = mm.sample(truth, choice, rng_for(st.seed, t, SIM))
                planned = None
            else:
                n, line = next_line(feed, stream)
                if line is None:
                    self.notes.append(f"the stream ended after {t - 1} observations; resume with more")
                    return False
                s_next, choice, planned = transition_of(mm, state.s, decision, line, stream, t)
            obs = observation(mm, state.s, choice, s_next, planned, (state.last or {}).get("estimates"))
        timings["observe"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        state.posteriors = state.learner.observe(obs)
        timings["update"] = time.perf_counter() - t0
        state.cumulative = state.cumulative + obs["cost"]
        rec, plan = self.plan_record(
            t, s_next, state.posteriors, obs, state.cumulative, timings, twin_rec, state.learner
        )
        emit(rec)
        state.s = s_next
        state.decision = flown_action(rec)
        if plan is not None:
            self.last_plan = (t, plan)
        return True
