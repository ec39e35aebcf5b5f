"""Collision-avoidance scenarios: validation, rendering, golden files."""

from pathlib import Path

import pytest

from tests.support import collision_toml
from twinguard.generator import load_scenario, parse_scenario, render_model
from twinguard.verifier.core.errors import ScenarioError

GOLDEN = Path(__file__).parent / "golden"
GOLDEN_ENCOUNTERS = {
    "enc_small": dict(name="enc_small"),
    "enc_gentle": dict(
        name="enc_gentle",
        bands=3,
        own=0,
        intruder=2,
        horizon=2,
        allow_aggressive=False,
        down=0.0,
        stay=0.7,
        up=0.3,
        failure_cost=0,
        costs={"g_flat": 2},
    ),
}


def golden_encounter(name):
    return parse_scenario(collision_toml(**GOLDEN_ENCOUNTERS[name]), f"{name}.toml")


@pytest.mark.parametrize("name", sorted(GOLDEN_ENCOUNTERS))
def test_rendered_encounter_matches_golden(name):
    assert render_model(golden_encounter(name)) == (GOLDEN / f"{name}.prism").read_text(), (
        "rendering changed; regenerate with `python -m tests.generator.regen_golden` and review the diff"
    )


def test_without_aggressive_manoeuvres_q_agg_is_not_a_parameter():
    text = render_model(golden_encounter("enc_gentle"))
    assert "const double q_agg;" not in text and "[a_up]" not in text
    assert "const double q_gen;" in text


def test_zero_probability_intruder_moves_are_not_rendered():
    text = render_model(golden_encounter("enc_gentle"))
    assert "0.0:" not in text and "0:" not in text.split("module intruder")[1].split("endmodule")[0]


def test_both_models_share_the_wing_damage_macro():
    shared = Path(__file__).parents[2] / "models"
    for t in ("uav_delivery.prism.j2", "collision_avoidance.prism.j2"):
        assert '{%- import "_wing_damage.prism.j2" as wing -%}' in (shared / t).read_text()


def test_default_costs_and_overrides():
    s = parse_scenario(collision_toml(costs={"g_flat": 2.5}), "x.toml")
    costs = {m.name: m.cost for m in s.manoeuvres}
    assert costs == {"g_up": 4.0, "g_flat": 2.5, "g_down": 4.0, "a_up": 8.0, "a_down": 8.0}
    assert {m.name: m.move for m in s.manoeuvres} == {"g_up": 1, "g_flat": 0, "g_down": -1, "a_up": 2, "a_down": -2}


BAD = [
    ("bands < 2", dict(bands=1, own=0, intruder=0), "encounter.bands", "must be >= 2"),
    ("T < 1", dict(horizon=0), "encounter.time_to_encounter", "must be >= 1"),
    ("own band out of range", dict(own=4), "encounter.own_initial", "must be <= 3"),
    ("intruder band out of range", dict(intruder=-1), "intruder.initial", "must be >= 0"),
    ("probabilities do not sum to 1", dict(down=0.3, stay=0.5, up=0.3), "intruder", "sum to 1.1"),
    ("negative probability", dict(down=-0.25, stay=1.0, up=0.25), "intruder.down", "must be >= 0"),
]


@pytest.mark.parametrize("kw,field,fragment", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_encounter_values(tmp_path, kw, field, fragment):
    path = tmp_path / "bad.toml"
    path.write_text(collision_toml(**kw))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.field == field and fragment in info.value.message
    assert info.value.line is not None


def test_two_bands_with_aggressive_manoeuvres_clamp():
    text = render_model(parse_scenario(collision_toml(bands=2, own=0, intruder=1), "x.toml"))
    assert "[a_up] ready -> q_agg:(own'=min(1, own+2))" in text


def test_intruder_probabilities_must_sum_to_exactly_one():
    third = 0.3333333333
    with pytest.raises(ScenarioError, match="not exactly 1"):
        parse_scenario(collision_toml(down=third, stay=third, up=third), "x.toml")


@pytest.mark.parametrize(
    "old,new,field",
    [
        ("allow_aggressive = true", "allow_agressive = false", "encounter.allow_agressive"),
        ("up = 0.25", "upp = 0.25", "intruder.upp"),
    ],
)
def test_typos_in_encounter_keys_are_errors(old, new, field):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(collision_toml().replace(old, new), "x.toml")
    assert info.value.field == field and "unknown key" in info.value.message
