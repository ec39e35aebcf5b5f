"""The template contract's action table, and that it names exactly the decision actions of the
models the templates render."""

import pytest

from tests.support import collision_toml, scenario_toml
from twinguard.generator import parse_scenario, write_model
from twinguard.verifier.core import contract

UAV_MANOEUVRES = [("gentle", "q_gen", None), ("aggressive", "q_agg", None)]


def test_uav_table_has_every_manoeuvre_in_every_direction():
    table = contract.action_table(contract.UAV, UAV_MANOEUVRES)
    assert set(table) == {f"{m}_{d}" for m in ("gentle", "aggressive") for d in ("north", "south", "east", "west")}
    assert table["aggressive_west"] == {
        "manoeuvre": "aggressive",
        "parameter": "q_agg",
        "direction": "west",
        "move": None,
    }
    for action, effect in table.items():
        assert action == contract.uav_action(effect["manoeuvre"], effect["direction"])
        assert effect["direction"] in contract.DIRECTIONS and effect["move"] is None


def test_directions_grow_northwards():
    assert contract.DIRECTIONS == {"north": (0, 1), "south": (0, -1), "east": (1, 0), "west": (-1, 0)}


def test_collision_table_has_one_action_per_manoeuvre_with_its_band_change():
    table = contract.action_table(
        contract.COLLISION, [("climb", "q_gen", 1), ("level", "q_gen", "0"), ("dive", "q_agg", -2.0)]
    )
    assert table == {
        "climb": {"manoeuvre": "climb", "parameter": "q_gen", "direction": None, "move": 1},
        "level": {"manoeuvre": "level", "parameter": "q_gen", "direction": None, "move": 0},
        "dive": {"manoeuvre": "dive", "parameter": "q_agg", "direction": None, "move": -2},
    }
    assert all(type(e["move"]) is int for e in table.values())


@pytest.mark.parametrize(
    "model, manoeuvres",
    [
        (contract.UAV, [("gentle", "q_gen", None), ("gentle", "q_agg", None)]),
        (contract.COLLISION, [("up", "q_gen", 1), ("up", "q_agg", 2)]),
        (contract.COLLISION, [("wear", "q_gen", 1)]),
        (contract.COLLISION, [("stop", "q_gen", 0)]),
    ],
)
def test_one_name_for_two_manoeuvres_is_refused(model, manoeuvres):
    with pytest.raises(ValueError, match="stands for two different manoeuvres"):
        contract.action_table(model, manoeuvres)


def test_not_decisions_are_wear_and_stop():
    assert set(contract.NOT_DECISIONS) == {contract.WEAR, contract.STOP} == {"wear", "stop"}


def _model_actions(prism_text: str) -> set[str]:
    import re

    return set(re.findall(r"^\s*\[(\w+)\]", prism_text.split("endmodule")[0], re.M))


def test_uav_template_actions_are_the_table_plus_wear_and_stop(tmp_path):
    s = parse_scenario(scenario_toml(width=2, height=2, targets=((1, 1),)), "tiny.toml")
    prism, _ = write_model(s, tmp_path)
    actions = _model_actions(prism.read_text())
    assert actions - set(contract.NOT_DECISIONS) == set(s.actions())
    assert set(contract.NOT_DECISIONS) <= actions


def test_collision_template_actions_are_the_table_plus_wear_and_stop(tmp_path):
    s = parse_scenario(collision_toml(bands=3, horizon=2), "enc.toml")
    prism, _ = write_model(s, tmp_path)
    actions = _model_actions(prism.read_text())
    table = s.actions()
    assert actions - set(contract.NOT_DECISIONS) == set(table)
    assert all(e["direction"] is None and isinstance(e["move"], int) for e in table.values())
