"""Aircraft vertical collision avoidance (the paper, section 4.1, case 2; after Kochenderfer et al.,
"Next-Generation Airborne Collision Avoidance System"): scenario validation.

The ownship closes on an intruder on the same x-y track; the time to encounter counts down from T
to 0. Five manoeuvres change the ownship's altitude band: gentle g_up / g_flat / g_down (+1, 0, -1
band, damage probability q_gen) and aggressive a_up / a_down (+2 / -2 bands, q_agg), clamped at the
lowest and highest band. The intruder moves between bands by a known random walk (clamped). At time
0 the same band is a near mid-air collision (crash), any other band the goal.
"""

from __future__ import annotations

from fractions import Fraction

from ._fields import Manoeuvre, _num, invariant_law, used_parameters, wing_terms
from ._toml import Doc
from .scenario import register_model

# Default manoeuvres and costs: level flight is cheapest; a gentle band change costs more, an
# aggressive two-band change more still (and risks more wing damage). A scenario may override them.
DEFAULT_MANOEUVRES = (
    Manoeuvre("g_up", "q_gen", 4.0, 1),
    Manoeuvre("g_flat", "q_gen", 1.0, 0),
    Manoeuvre("g_down", "q_gen", 4.0, -1),
    Manoeuvre("a_up", "q_agg", 8.0, 2),
    Manoeuvre("a_down", "q_agg", 8.0, -2),
)
INTRUDER_MOVES = (("down", -1), ("stay", 0), ("up", 1))


@register_model("collision_avoidance", {"encounter", "intruder"}, DEFAULT_MANOEUVRES)
def _validate_collision(doc: Doc, fields: dict) -> dict:
    doc.table("encounter")
    doc.check_keys("encounter", {"bands", "own_initial", "time_to_encounter", "allow_aggressive"})
    bands = doc.integer("encounter.bands", lo=2, hi=100)
    own = doc.integer("encounter.own_initial", lo=0, hi=bands - 1)
    horizon = doc.integer("encounter.time_to_encounter", lo=1, hi=500)
    allow_aggressive = doc.get("encounter.allow_aggressive", True)
    if not isinstance(allow_aggressive, bool):
        raise doc.error("encounter.allow_aggressive", f"must be true or false, got {allow_aggressive!r}")
    doc.table("intruder")
    doc.check_keys("intruder", {"initial", "down", "stay", "up"})
    intruder = doc.integer("intruder.initial", lo=0, hi=bands - 1)
    probs = {}
    for name, _ in INTRUDER_MOVES:
        probs[name] = doc.number(f"intruder.{name}", {"down": 0.25, "stay": 0.5, "up": 0.25}[name], lo=0.0, hi=1.0)
    total = sum(Fraction(repr(p)) for p in probs.values())  # exactly, as Storm's builder adds them
    if total != 1:
        raise doc.error(
            "intruder",
            f"the intruder's move probabilities down + stay + up sum to {float(total):.12g}, not exactly 1",
            hint="write them as decimals that add up to 1",
        )
    manoeuvres = fields["manoeuvres"]
    # "aggressive" means a change of two bands or more; allow_aggressive = false drops those
    flown = [m for m in manoeuvres if allow_aggressive or abs(m.move) < 2]  # moves clamp at the edges
    if not flown:
        raise doc.error("encounter.allow_aggressive", "no manoeuvre is left to fly")
    fl = fields["damage"].failure_level
    params_used = used_parameters(fields["laws"], flown, fields["damage"])
    law = lambda m: fields["laws"].get(m.parameter) or invariant_law(m.parameter, fl)
    intruder_branches = [
        {"p": _num(p), "delta": d}
        for (name, d), p in zip(INTRUDER_MOVES, (probs[n] for n, _ in INTRUDER_MOVES))
        if p > 0
    ]
    context = {
        "bands": bands,
        "own_initial": own,
        "intruder_initial": intruder,
        "horizon": horizon,
        "flown": [
            {
                "name": m.name,
                "parameter": m.parameter,
                "cost": _num(m.cost),
                "move": m.move,
                **wing_terms(law(m), fields["damage"]),
            }
            for m in flown
        ],
        "parameters_used": params_used,
        "intruder": intruder_branches,
    }
    z1, z2 = fields["damage"].initial
    levels = (fields["damage"].failure_level - z1 + 1) * (fields["damage"].failure_level - z2 + 1)
    # own band x intruder band x time x damage levels x the pending sub-step: an upper bound
    states = bands * bands * (horizon + 1) * levels * (len(flown) + 1)
    return {"context": context, "allow_aggressive": allow_aggressive, "estimated_states": states}
