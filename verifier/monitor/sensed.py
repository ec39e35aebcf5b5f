"""A mission flown by its strain sensors (``[monitor] sensing = "strain"``): the physical asset
moves, its wing is sensed, the digital twin filters the damage, and the planner goes on from the
filtered state; the posteriors learn from the filter's expected counts, not from exact trials."""

from __future__ import annotations

import json
from pathlib import Path

from twinguard.verifier.core import risk
from twinguard.verifier.core.errors import UsageError

from .learning import level_counts
from .model import MissionModel
from .settings import MissionSettings

__all__ = ["strain_twin", "sensed_step", "sensed_counts"]


def strain_twin(mm: MissionModel, settings: MissionSettings, folder: Path | None):
    """The strain-sensing twin of a sensed mission, or None; ``folder``: a run folder of its own,
    where sensors.json keeps the estimator's figures with the log."""
    if settings.sensing != "strain":
        return None
    if mm.template is None:  # MonitorOptions.resolve refuses it first, naming the option
        raise UsageError("--sensing strain simulates the UAV wing's strain gauges; a PRISM model's states are observed")
    from twinguard.verifier.core.files import write_text
    from twinguard.verifier.core.runs import cache_dir
    from twinguard.verifier.twin.assimilation import StrainTwin
    from twinguard.verifier.twin.sensors import sensors_document

    sensing = StrainTwin(mm.template, cache_dir())
    if folder is not None:
        doc = sensors_document(sensing.sensor, sensing.confusion.as_dict())
        write_text(folder / "sensors.json", json.dumps(doc) + "\n")
    return sensing


def sensed_step(mm: MissionModel, sensing, s: int, s_phys: int, decision: str, truth, posteriors, rng_sim, rng_sense):
    """Fly the manoeuvre on the physical asset (its randomness ``rng_sim``), sense its wing
    (``rng_sense``), estimate and filter the damage; the next planning state is the position with
    the filtered damage (its MAP). (next physical state, next planning state, observation, twin record)."""
    scenario = mm.template
    if scenario is None:
        raise UsageError("a sensed step flies a scenario's manoeuvre; a PRISM model's states are observed")
    choice = mm.choices(s_phys)[decision]
    nxt_phys = mm.sample(truth, choice, rng_sim)
    i1, i2 = mm.z
    true_levels = (int(mm.table[nxt_phys, i1]), int(mm.table[nxt_phys, i2]))
    estimate = sensing.sense(true_levels, rng_sense)
    m = mm.manoeuvre_of(decision)
    info, counts = sensed_counts(mm, sensing, m.parameter, posteriors, estimate)
    if mm.status(nxt_phys) == "flying":
        s_next = mm.built.state_index(
            {**mm.valuation(nxt_phys), "z1": info["map"][0], "z2": info["map"][1]}, what="the filtered state"
        )
    else:
        s_next = nxt_phys  # the mission is over: goal or crash is what physically happened
    crashed = bool(mm.crash[nxt_phys])
    obs = {
        "from": mm.valuation(s),
        "action": decision,
        "to": mm.valuation(s_next),
        "parameter": m.parameter,
        **counts,
        "cost": float(m.cost) + (float(scenario.failure_cost) if crashed else 0.0),
    }
    twin_rec = {
        "truth": {"z1": true_levels[0], "z2": true_levels[1]},
        "estimate": {"z1": estimate[0], "z2": estimate[1]},
        "filtered_mean": info["mean"],
        "filtered_map": {"z1": info["map"][0], "z2": info["map"][1]},
    }
    return nxt_phys, s_next, obs, twin_rec


def sensed_counts(mm: MissionModel, sensing, parameter: str, posteriors, estimate) -> tuple[dict, dict]:
    """Filter one sensed step of class ``parameter``: the filter's summary and the observation's
    expected counts. The filter advances each panel with the posterior mean of its level's
    parameter (times its factor, the scale capped like the estimates)."""
    law = mm.laws[parameter]
    if not law.state_dependent:
        info = sensing.assimilate(parameter, risk.mean(posteriors[parameter]), estimate)
        return info, {"trials": info["successes"], "trial_weights": info["weights"]}
    cap = mm.caps.get
    rates = [f * min(risk.mean(posteriors[p]), cap(p, 1.0)) for p, f in zip(law.parameters, law.factors)]
    info = sensing.assimilate_levels(rates, estimate)
    return info, level_counts(law, info["successes"], info["weights"])
