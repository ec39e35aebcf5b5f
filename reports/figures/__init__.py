"""The figures of the reports, drawn from plain data (the JSON of a run: report.json,
mission.jsonl, policy maps, sensors.json, prediction.json).

Every function draws with matplotlib's object API (``Figure`` + Agg/SVG canvas, never pyplot, no
global backend switch) and writes one file whose format follows the suffix (.svg, .png).  Output
is deterministic: fixed SVG hash salt, text as paths, no dates in the metadata -- the same data
gives byte-identical files.  Text that comes from a run (parameter or action names) is drawn
literally (no mathtext).
"""

from ._style import label, manoeuvre_colours, save, styled
from .distributions import betas, pareto, risk_measures
from .explanation import critical_map
from .mission import mission_actions, mission_cost, mission_safety
from .policy_maps import has_map_drawing, policy_map
from .shield import shield_budget, shield_map
from .twin import plot_confusion, plot_prediction, plot_state_evolution

__all__ = [
    "styled",
    "save",
    "label",
    "manoeuvre_colours",
    "policy_map",
    "has_map_drawing",
    "critical_map",
    "betas",
    "pareto",
    "risk_measures",
    "mission_cost",
    "mission_safety",
    "mission_actions",
    "shield_budget",
    "shield_map",
    "plot_confusion",
    "plot_state_evolution",
    "plot_prediction",
]
