"""The template contract: the names a model rendered from ``models/`` gives its labels, reward,
variables and actions, and that the verifier, the monitor, the twin and the reports rely on. The
templates receive these names from the generator; nothing else spells them.

A PRISM file of the user's needs only the labels and the reward (its names can be given on the
command line); the variables and actions below are what twinguard's own templates add, and what
the monitor and the policy maps read.
"""

from __future__ import annotations

from collections.abc import Iterable

# labels and reward of every mission model
GOAL = "goal"  # the mission succeeded (absorbing, free)
CRASH = "crash"  # a wing failure or a collision (absorbing, free)
DONE = "done"  # goal | crash
COST = "cost"  # manoeuvre costs plus the expected failure cost
STEPS = "steps"  # 1 per step before goal or crash (the monitor's engine bounds errors with it)

# variables of the wing-damage macro (models/_wing_damage.prism.j2)
DAMAGE = ("z1", "z2")  # damage level of panel 1 and panel 2
PENDING = "pending"  # the manoeuvre whose panel-2 sub-step is pending (0: none)

# actions that are not decisions
WEAR = "wear"  # the panel-2 sub-step of the manoeuvre just flown
STOP = "stop"  # the self-loop of goal and crash states
NOT_DECISIONS = (WEAR, STOP)

# model kinds (a scenario's [scenario] model, the template models/<kind>.prism.j2)
UAV = "uav_delivery"
COLLISION = "collision_avoidance"

# UAV moves: direction -> (dx, dy); y grows northwards
DIRECTIONS = {"north": (0, 1), "south": (0, -1), "east": (1, 0), "west": (-1, 0)}


def uav_action(manoeuvre: str, direction: str) -> str:
    """The action of flying ``manoeuvre`` one cell towards ``direction`` in the UAV model."""
    return f"{manoeuvre}_{direction}"


def action_table(model: str, manoeuvres: Iterable[tuple[str, str, int]]) -> dict[str, dict]:
    """Every decision action of a model -> its effect: ``{"manoeuvre", "parameter", "direction",
    "move"}`` (direction: the UAV's heading, None for an encounter; move: the encounter's band
    change, None for the UAV). ``manoeuvres``: (name, parameter, move) triples of the manoeuvres
    the model flies. Raises ValueError when two (manoeuvre, direction) pairs give one name."""
    out: dict[str, dict] = {}
    for name, parameter, move in manoeuvres:
        effects: list[tuple[str, dict[str, object]]]
        if model == UAV:
            effects = [(uav_action(name, d), {"direction": d, "move": None}) for d in DIRECTIONS]
        else:
            effects = [(name, {"direction": None, "move": int(move)})]
        for action, effect in effects:
            if action in out or action in NOT_DECISIONS:
                raise ValueError(f"the action name {action!r} stands for two different manoeuvres")
            out[action] = {"manoeuvre": name, "parameter": parameter, **effect}
    return out
