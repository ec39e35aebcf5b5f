"""An observed step as the log records it: its transition, its trials and its cost.

The trials are the model's own (:meth:`MissionModel.trials <.model.MissionModel.trials>`, the rule of
:mod:`.steps`); this module only writes them down. A scenario's step names the manoeuvre class
flown (``parameter``), the parameter of each trial where the class's damage depends on the level
(``trial_parameters``: the band of the panel's level before the step) and the growth factors where
one is not 1 (``trial_factors``) -- the records the monitor has always written. A scenario's
``[monitor] trials = "per_step"`` (the paper's count, not the model's likelihood) makes the step
one trial: 1 if any factor was a success. A twin's step names the parameter of every trial
(``trial_parameters``; ``parameter`` is the first one's, null for a step that depends on no
parameter).

Cost: a scenario's step costs its manoeuvre, plus the failure cost when it crashed (the model's
reward prices a crash as an expected cost on the manoeuvre: what was paid is the scenario's). A
twin's step costs the model's reward along its path (each choice taken, its state reward included)
at the estimates the step was flown with -- the amount paid wherever the reward is a constant;
where several paths lead to the same next state, their expected reward given that state.
"""

from __future__ import annotations

import numpy as np

from .model import MissionModel


def observation(
    mm: MissionModel, s: int, choice: int, s_next: int, planned: str | None, estimates: dict[str, float] | None
) -> dict:
    """The observation record of the step from s by ``choice`` to ``s_next`` (``planned``: the
    action the plan chose, when the asset flew another; ``estimates``: the step's own)."""
    action = mm.action_names[choice]
    trials = mm.trials(choice, s_next)
    ys = [t.y for t in trials]
    obs: dict = {"from": mm.valuation(s), "action": action, "to": mm.valuation(s_next)}
    if mm.template is not None:
        m = mm.manoeuvre_of(action)
        obs["parameter"] = m.parameter
        if mm.template.monitor.trials == "per_step":
            obs["trials"] = [int(any(ys))]
        else:
            obs["trials"] = ys
            if mm.laws[m.parameter].state_dependent:  # the band (and factor) of each panel's level
                obs["trial_parameters"] = [t.parameter for t in trials]
                if any(t.factor != 1.0 for t in trials):
                    obs["trial_factors"] = [t.factor for t in trials]
        cost = float(m.cost) + (float(mm.template.failure_cost) if mm.crash[s_next] else 0.0)
    else:
        obs["parameter"] = trials[0].parameter if trials else None
        obs["trials"] = ys
        obs["trial_parameters"] = [t.parameter for t in trials]
        if any(t.factor != 1.0 for t in trials):
            obs["trial_factors"] = [t.factor for t in trials]
        cost = path_cost(mm, choice, s_next, estimates)
    obs["cost"] = cost
    if planned is not None and planned != action:
        obs["deviation"] = {"planned": planned}
    return obs


def path_cost(mm: MissionModel, choice: int, s_next: int, estimates: dict[str, float] | None) -> float:
    """The model's reward along the step (module docstring)."""
    q = dict(estimates) if estimates else mm.built.probe()
    paths = mm.rule.paths(choice, s_next)
    rows = [_rows_of(mm, choice, path) for path in paths]
    flat = np.array([r for rs in rows for r in rs], dtype=np.int64)
    costs = dict(zip(flat.tolist(), mm.engine.am.costs(q, flat).tolist()))  # the rows the paths take only
    if len(paths) == 1:
        return float(sum(costs[r] for r in rows[0]))
    values = [float(q[n]) for n in mm.parameters]
    weights = []
    for path in paths:
        w = 1.0
        for e in path:
            w *= mm.rule.entry(e)(values)
        weights.append(w)
    total = sum(weights)
    return float(sum(w * sum(costs[r] for r in rs) for w, rs in zip(weights, rows)) / total)


def _rows_of(mm: MissionModel, choice: int, path: list[int]) -> list[int]:
    """The choices a path of a step takes: the decision's, then each sub-step state's one."""
    return [choice] + [int(mm.groups[int(mm.rule.matrix.indices[e])]) for e in path[:-1]]
