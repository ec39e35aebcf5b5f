"""The report figures drawn from plain data: policy maps follow the run's action table (not the
action names), the writers are deterministic, and an unknown format is a usage error."""

import math

import numpy as np
import pytest

from twinguard.reports import figures
from twinguard.reports.figures import mission as mission_figures
from twinguard.reports.figures import policy_maps
from twinguard.verifier.core import contract
from twinguard.verifier.core.errors import UsageError

MANOEUVRES = [
    {"name": "gentle", "parameter": "q_gen", "cost": 2.0},
    {"name": "aggressive", "parameter": "q_agg", "cost": 1.0},
]
# names that hint at a band change the action table contradicts (go_down changes one band, not two)
ENCOUNTER = [
    {"name": "go_up", "parameter": "q_gen", "cost": 1.0},
    {"name": "stay", "parameter": "q_gen", "cost": 1.0},
    {"name": "go_down", "parameter": "q_agg", "cost": 3.0},
]


@pytest.fixture
def drawn(monkeypatch):
    """The figures the drawing functions save, in order (then saved as usual)."""
    seen = []

    def keep(save):
        def wrapper(fig, path):
            seen.append(fig)
            return save(fig, path)

        return wrapper

    monkeypatch.setattr(policy_maps, "save", keep(policy_maps.save))
    monkeypatch.setattr(mission_figures, "save", keep(mission_figures.save))
    return seen


def _arrows(ax) -> set[tuple]:
    """(x, y, dx, dy) of every arrow on the axes, rounded."""
    from matplotlib.quiver import Quiver

    out = set()
    for q in [c for c in ax.collections if isinstance(c, Quiver)]:
        for (x, y), u, v in zip(q.get_offsets(), np.ravel(q.U), np.ravel(q.V)):
            out.add((round(float(x), 6), round(float(y), 6), round(float(u), 6), round(float(v), 6)))
    return out


def _uav(actions=None):
    scen = {
        "model": contract.UAV,
        "name": "tiny",
        "manoeuvres": MANOEUVRES,
        "context": {"width": 3, "height": 2, "start": [0, 0], "targets": [[2, 1]], "no_fly": []},
        "damage": {"initial": [0, 0], "failure_level": 1},
    }
    if actions is not None:
        scen["actions"] = actions
    return scen


def _uav_doc(rows):
    return {
        "schema": "twinguard.policy-map/1",
        "objective": "min_cost",
        "variables": ["x", "y", "k", "z1", "z2", "pending", "action"],
        "initial": {"x": 0, "y": 0, "k": 0, "z1": 0, "z2": 0, "pending": 0},
        "states": [[x, y, 0, 0, 0, 0, a] for x, y, a in rows],
    }


def test_uav_policy_map_draws_the_direction_of_the_action_table(tmp_path, drawn):
    # the table, not the name, says where an action goes: "hop" flies east, "gentle_north" south
    actions = {
        "hop": {"manoeuvre": "gentle", "parameter": "q_gen", "direction": "east", "move": None},
        "gentle_north": {"manoeuvre": "aggressive", "parameter": "q_agg", "direction": "south", "move": None},
    }
    doc = _uav_doc([(0, 0, "hop"), (1, 1, "gentle_north"), (2, 0, "unknown_west")])
    path = figures.policy_map(doc, _uav(actions), tmp_path / "map.svg")
    assert path == tmp_path / "map.svg" and path.read_bytes().startswith(b"<?xml")
    (fig,) = drawn
    assert _arrows(fig.axes[0]) == {(0.0, 0.0, 0.62, 0.0), (1.0, 1.0, 0.0, -0.62)}
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "gentle" in legend and "aggressive" in legend


def test_uav_policy_map_of_an_older_run_rebuilds_the_table_from_the_manoeuvres(tmp_path, drawn):
    doc = _uav_doc([(0, 0, "gentle_north"), (1, 0, "aggressive_west"), (2, 1, "hop")])
    figures.policy_map(doc, _uav(), tmp_path / "map.svg")
    assert _arrows(drawn[0].axes[0]) == {(0.0, 0.0, 0.0, 0.62), (1.0, 0.0, -0.62, 0.0)}


def _encounter(actions=None):
    scen = {
        "model": contract.COLLISION,
        "name": "enc",
        "manoeuvres": ENCOUNTER,
        "context": {"bands": 3, "own_initial": 1, "intruder_initial": 1, "horizon": 2},
        "damage": {"initial": [0, 0], "failure_level": 1},
    }
    if actions is not None:
        scen["actions"] = actions
    return scen


def _encounter_doc():
    return {
        "schema": "twinguard.policy-map/1",
        "objective": "min_cost",
        "variables": ["own", "t", "z1", "z2", "pending", "intruder", "action"],
        "initial": {"own": 1, "t": 2, "z1": 0, "z2": 0, "pending": 0, "intruder": 1},
        "states": [[1, 2, 0, 0, 0, 1, "go_up"], [0, 1, 0, 0, 0, 1, "go_down"], [2, 1, 0, 0, 0, 1, "stay"]],
    }


def _encounter_arrow(t, own, move):
    norm = math.hypot(1, move)
    return (float(t), float(own), round(-0.62 / norm, 6), round(0.62 * move / norm, 6))


def test_collision_policy_map_draws_the_band_change_of_the_action_table(tmp_path, drawn):
    table = contract.action_table(
        contract.COLLISION, [("go_up", "q_gen", 1), ("stay", "q_gen", 0), ("go_down", "q_agg", -1)]
    )
    figures.policy_map(_encounter_doc(), _encounter(table), tmp_path / "enc.svg")
    (fig,) = drawn
    panel = next(ax for ax in fig.axes if ax.get_title().startswith("intruder band 1,"))
    assert _arrows(panel) == {_encounter_arrow(2, 1, 1), _encounter_arrow(1, 0, -1), _encounter_arrow(1, 2, 0)}


def test_collision_policy_map_without_a_table_draws_no_band_change(tmp_path, drawn):
    figures.policy_map(_encounter_doc(), _encounter(), tmp_path / "enc.svg")
    panel = next(ax for ax in drawn[0].axes if ax.get_title().startswith("intruder band 1,"))
    assert {a[3] for a in _arrows(panel)} == {0.0}


def test_a_plain_prism_model_has_no_policy_map(tmp_path):
    scen = {"model": None, "manoeuvres": []}
    assert figures.policy_map(_uav_doc([]), scen, tmp_path / "none.svg") is None
    assert not (tmp_path / "none.svg").exists()


def test_mission_actions_rows_follow_the_action_table(tmp_path, drawn):
    actions = {
        "hop": {"manoeuvre": "gentle", "parameter": "q_gen", "direction": "east", "move": None},
        "rest": {"manoeuvre": "aggressive", "parameter": "q_agg", "direction": None, "move": None},
    }
    steps = [
        {"t": t, "decision": {"action": a, "policy": "min_cost"}}
        for t, a in enumerate(["hop", "rest", "hop", "gentle_north"])
    ]
    figures.mission_actions(steps, _uav(actions), tmp_path / "actions.svg")
    (fig,) = drawn
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()] == ["east", "aggressive", "gentle_north"]


def _mission_steps():
    steps = []
    for t in range(4):
        plan = {
            "safety": {"value": 0.95 - 0.01 * t, "lower": 0.94 - 0.01 * t, "upper": 0.96 - 0.01 * t},
            "max_safety": {"value": 0.97, "lower": 0.97, "upper": 0.97},
            "expected_cost_to_go": {"value": 30.0 - 10 * t, "lower": 29.0 - 10 * t, "upper": 31.0 - 10 * t},
        }
        steps.append(
            {
                "t": t,
                "cumulative_cost": 10.0 * t,
                "plan": plan if t < 3 else None,
                "decision": {"action": "gentle_east", "policy": "max_safety" if t == 1 else "min_cost"},
                "alert": {"kind": "threshold"} if t == 1 else None,
            }
        )
    return steps


DRAWINGS = {
    "betas": lambda p: figures.betas(
        [
            {
                "name": "q_gen",
                "prior": (2, 20),
                "posterior": (3, 40),
                "alpha": 0.25,
                "estimator": "cvar",
                "estimate": 0.1,
                "true": 0.05,
            }
        ],
        p,
    ),
    "pareto": lambda p: figures.pareto(
        [{"cost": 10, "safety": 0.9}, {"cost": 20, "safety": 0.99}],
        p,
        threshold=0.95,
        marks={"optimal": {"cost": 15, "safety": 0.95}},
    ),
    "mission_cost": lambda p: figures.mission_cost(_mission_steps(), p, initial_expected=30.0),
    "mission_safety": lambda p: figures.mission_safety(_mission_steps(), p, threshold=0.9),
    "mission_actions": lambda p: figures.mission_actions(_mission_steps(), _uav(), p),
}


@pytest.mark.parametrize("name", sorted(DRAWINGS))
def test_figures_are_written_and_byte_identical_when_drawn_again(tmp_path, name):
    first = DRAWINGS[name](tmp_path / "a" / f"{name}.svg")
    again = DRAWINGS[name](tmp_path / "b" / f"{name}.svg")
    assert first == tmp_path / "a" / f"{name}.svg" and again == tmp_path / "b" / f"{name}.svg"
    data = first.read_bytes()
    assert data.startswith(b"<?xml") and b"<svg" in data
    assert b"<dc:date>" not in data  # no time stamp in the metadata
    assert again.read_bytes() == data


@pytest.mark.parametrize("name", sorted(DRAWINGS))
def test_an_unknown_figure_format_is_a_usage_error(tmp_path, name):
    with pytest.raises(UsageError, match="unknown format .gif"):
        DRAWINGS[name](tmp_path / f"{name}.gif")
    assert not (tmp_path / f"{name}.gif").exists()


def test_figures_without_data_are_not_drawn(tmp_path):
    assert figures.betas([], tmp_path / "b.svg") is None
    assert figures.pareto([{"cost": "inf", "safety": 0.9}], tmp_path / "p.svg") is None
    assert figures.mission_safety([{"t": 0, "plan": None}], tmp_path / "s.svg") is None
    assert figures.mission_actions([{"t": 0, "decision": {"action": None}}], None, tmp_path / "a.svg") is None
    assert list(tmp_path.iterdir()) == []


def test_risk_measures_are_ordered_in_the_upper_tail():
    rm = figures.risk_measures((2, 20), 0.25)
    assert rm["MAP"] < rm["mean"] < rm["VaR"] < rm["CVaR"] < 1
    assert rm["MAP"] == pytest.approx(1 / 20)
