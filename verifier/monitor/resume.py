"""Resuming a mission from its log (``Mission.run(resume=True)``): the log's hash chain, header and
continuity checked; the posteriors, estimates and observations (and the filter) replayed from it and
checked record by record; the last plan computed again and checked against its record; missing
artefacts (policy maps) restored. Nothing but the log is needed: a resumed run writes the records
an uninterrupted one would have written."""

from __future__ import annotations

from typing import TYPE_CHECKING

from twinguard.verifier.core import risk
from twinguard.verifier.core.errors import LogError
from twinguard.verifier.core.missionlog import CHAIN, drop_incomplete_tail, read_log, strip_internal
from twinguard.verifier.core.options import ROBUST

from .learning import Learner, estimates_of, priors_of
from .log_writer import check_continuity, check_header, check_same
from .mission_state import MissionState
from .observe import observation
from .plan import Plan
from .sensed import sensed_counts
from .shield import flown_action
from .summary import summary as mission_summary

if TYPE_CHECKING:
    from .loop import Mission


def replay(mission: Mission, state: MissionState, sensing) -> dict | None:
    """Resume from the log: its hash chain, header and continuity; the posteriors, estimates and
    observations (and the filter) replayed from it; the last plan and the summary computed again;
    missing artefacts restored. Continue from its last step, or return the summary if it is over."""
    mm, path = mission.mm, mission.log_path
    header, steps, summ, notes = read_log(path)
    mission.notes += notes
    check_header(
        header,
        mm.scenario,
        mission.settings,
        {k: d.as_dict() for k, d in priors_of(mm.scenario, mm.parameters).items()},
        path,
        mm.model_sha256,
    )
    check_continuity(steps, path)
    replay_steps(mission, state, sensing, steps)
    state.steps = steps
    state.last = steps[-1] if steps else None
    if state.last is not None:
        last = state.last
        state.t = last["t"]
        state.s = state.s_phys = mm.built.state_index(last["state"], what=f"{path}:{last['_line']} state")
        if sensing is not None:
            state.s_phys = mm.built.state_index(
                {**last["state"], **last["twin"]["truth"]}, what=f"{path}:{last['_line']} physical state"
            )
        state.cumulative = last["cumulative_cost"]
        state.decision = flown_action(last)
        state.first = steps[0]
        if summ is None:
            replan(mission, steps, len(steps) - 1, state.learner)  # the decision to continue with
        restore_final_map(mission, steps, over=summ is not None or state.decision is None)
    restore_first_map(mission, steps)
    if mission.explainer is not None:
        mission.explainer.missing(steps)
    state.last_hash = (summ or state.last or header)["hash"]
    if summ is not None:
        assert state.last is not None and state.first is not None  # read_log refuses a summary without a step
        again = mission_summary(mm.scenario, mission.settings, state.first, state.last, state.posteriors, state.alerts)
        check_same(summ, again, path, "the summary")
        drop_incomplete_tail(path)  # every check passed: only now may the file change
        if mission.last_plan is not None:
            mission.write_policy_map(mission.last_plan[1], "policy_final.json", mission.last_plan[0])
        return {k: v for k, v in strip_internal(summ).items() if k not in CHAIN}
    drop_incomplete_tail(path)
    return None


def replay_steps(mission: Mission, state: MissionState, sensing, steps: list[dict]) -> None:
    """The posteriors follow from the observations alone, the estimates from the posteriors, an
    observation's trials and cost from its transition; a simulated step flies its decision."""
    mm, path = mission.mm, mission.log_path
    for prev, r in zip([None] + steps, steps):
        obs, n = r["observation"], r["_line"]
        if obs is not None and sensing is not None:  # the filter follows the same estimates
            est = r["twin"]["estimate"]
            _, counts = sensed_counts(mission.mm, sensing, obs["parameter"], state.posteriors, (est["z1"], est["z2"]))
            if any(obs.get(k) != v for k, v in counts.items()) or set(obs) & {
                "trial_parameters",
                "trial_factors",
            } - set(counts):
                raise LogError(
                    f"line {n}: the expected trials do not follow from the logged estimates", file=str(path), line=n
                )
        elif obs is not None:
            s_from = mm.built.state_index(obs["from"], what=f"{path}:{n} observation")
            s_to = mm.built.state_index(obs["to"], what=f"{path}:{n} observation")
            again = observation(
                mm,
                s_from,
                mm.choices(s_from)[obs["action"]],
                s_to,
                (obs.get("deviation") or {}).get("planned"),
                prev["estimates"] if prev is not None else None,
            )
            if again != obs:
                raise LogError(
                    f"line {n}: the observation's trials, parameter or cost do not follow from its transition",
                    file=str(path),
                    line=n,
                )
        if obs is not None and mission.settings.simulated and prev is not None and flown_action(prev) != obs["action"]:
            raise LogError(
                f"line {n}: the simulated step did not fly the decision of the step before", file=str(path), line=n
            )
        if obs is not None:
            state.posteriors = state.learner.observe(obs)
            state.observations.append(obs)
        if {k: d.as_dict() for k, d in state.posteriors.items()} != r["posteriors"]:
            raise LogError(
                f"line {n}: the posteriors do not follow from the logged observations", file=str(path), line=n
            )
        if estimates_of(state.posteriors, mission.settings, mm.caps) != r["estimates"]:
            raise LogError(f"line {n}: the estimates do not follow from the posteriors", file=str(path), line=n)
        if mission.shield is not None:
            mission.shield.replay(r, mm.built.state_index(r["state"], what=f"{path}:{n} state"), str(path))
        state.alerts += r.get("alert") is not None


def replan(mission: Mission, steps: list[dict], i: int, learner: Learner | None = None) -> Plan | None:
    """Plan step ``steps[i]`` of the log again (deterministic, from the log's own inputs, which
    the replay has checked) and check that it is the logged record; the plan. The engine's
    certified solves start from the solution of the step before, so with the engine every
    planned step up to i is planned again in order (and checked), as the mission planned them;
    otherwise a pipelined step flew the solution of the step before it: that solution is
    computed again first. ``learner``: the mission's, for the last step's speculation."""
    mm = mission.mm
    mission.previous = None
    chained = on_engine(mission) and mm.engine.certifying
    plan = None
    for k in range(i + 1) if chained else [i]:
        r, before = steps[k], steps[k - 1] if k > 0 else None
        if k < i and not r.get("plan"):
            continue
        if not chained and (r.get("plan") or {}).get("route") == "pipelined" and before is not None:
            s_before = mm.built.state_index(before["state"], what=f"{mission.log_path}:{before['_line']} state")
            mission.previous = (mm.engine.solve(before["estimates"], s_before), before["plan"]["gap"])
        posteriors = {n: risk.Beta(d["alpha"], d["beta"]) for n, d in r["posteriors"].items()}
        s = mm.built.state_index(r["state"], what=f"{mission.log_path}:{r['_line']} state")
        rec, plan = mission.plan_record(
            r["t"],
            s,
            posteriors,
            r["observation"],
            r["cumulative_cost"],
            {},
            r.get("twin"),
            learner if k == i else None,
        )
        check_same(r, rec, mission.log_path, f"the step t={r['t']}")
        if plan is not None:
            mission.last_plan = (r["t"], plan)
    return plan


def on_engine(mission: Mission) -> bool:
    """Does this mission plan on the engine (its point estimates, not the robust box)?"""
    st = mission.settings
    return st.planner == "engine" and st.estimator != ROBUST


def restore_final_map(mission: Mission, steps: list[dict], *, over: bool) -> None:
    """policy_final.json, if a kill came after the last step (a goal, a crash, the last allowed
    step: no plan of its own) and before the file: the last step that planned is planned again,
    so that the map is the one an uninterrupted run draws (its policy at that step)."""
    if not over or not mission.policy_maps or (mission.log_path.parent / "policy_final.json").exists():
        return
    planned = [i for i, r in enumerate(steps) if r.get("plan")]
    if not planned:  # no step planned (it began at a goal): no final map either
        return
    i = planned[-1]
    replan(mission, steps, i)


def restore_first_map(mission: Mission, steps: list[dict]) -> None:
    """policy_t0.json, if a kill came between the t = 0 record and the file."""
    if not mission.policy_maps or not steps or (mission.log_path.parent / "policy_t0.json").exists():
        return
    kept, mission.previous = mission.previous, None
    _, plan = mission.plan_record(
        0, mission.mm.init, priors_of(mission.mm.scenario, mission.mm.parameters), None, 0.0, {}, steps[0].get("twin")
    )
    mission.previous = kept
    mission.write_policy_map(plan, "policy_t0.json", 0)
