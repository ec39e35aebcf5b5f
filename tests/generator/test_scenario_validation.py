"""Every invalid scenario value is reported with its file, line and field, and exit code 2."""

from pathlib import Path

import pytest

from tests.support import scenario_toml
from twinguard.generator import load_scenario, parse_scenario, prior_from_mode
from twinguard.verifier.core.errors import ScenarioError


def _replace(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


BASE = scenario_toml()

# (description, old line, new line, field named, message fragment[, text of the line to name])
CASES = [
    ("width zero", "width = 3", "width = 0", "grid.width", "must be >= 1"),
    ("height not int", "height = 3", "height = 2.5", "grid.height", "must be an integer"),
    ("start outside", "start = [0, 0]", "start = [5, 0]", "grid.start", "outside the 3 x 3 grid"),
    ("target outside", "targets = [[2, 2]]", "targets = [[2, 3]]", "grid.targets", "outside the 3 x 3 grid"),
    ("no-fly outside", "no_fly = []", "no_fly = [[-1, 0]]", "grid.no_fly", "outside the 3 x 3 grid"),
    ("start no-fly", "no_fly = []", "no_fly = [[0, 0]]", "grid.start", "is a no-fly cell", "start = "),
    ("target no-fly", "no_fly = []", "no_fly = [[2, 2]]", "grid.targets", "is a no-fly cell", "targets = "),
    (
        "target unreachable",
        "no_fly = []",
        "no_fly = [[1, 2], [2, 1]]",
        "grid.targets",
        "cannot be reached",
        "targets = ",
    ),
    ("target at start", "targets = [[2, 2]]", "targets = [[0, 0]]", "grid.targets", "already is"),
    ("no targets", "targets = [[2, 2]]", "targets = []", "grid.targets", "non-empty"),
    ("initial level too high", "initial = [0, 0]", "initial = [0, 3]", "damage.initial", "out of range"),
    ("initial negative", "initial = [0, 0]", "initial = [-1, 0]", "damage.initial", "out of range"),
    ("failure level too high", "failure_level = 3", "failure_level = 9", "damage.failure_level", "must be <= 8"),
    ("failure level zero", "failure_level = 3", "failure_level = 0", "damage.failure_level", "must be >= 1"),
    ("negative cost", "cost = 25", "cost = -1", "manoeuvres.gentle.cost", "must be >= 0"),
    ("negative failure cost", "cost = 100", "cost = -5", "failure.cost", "must be >= 0"),
    ("prior alpha zero", "alpha = 2, beta = 20", "alpha = 0, beta = 20", "parameters.q_gen.prior.alpha", "must be > 0"),
    (
        "prior beta negative",
        "alpha = 2, beta = 8",
        "alpha = 2, beta = -1",
        "parameters.q_agg.prior.beta",
        "must be > 0",
    ),
    ("threshold above one", "threshold = 0.9", "threshold = 1.5", "verify.threshold", "must be <= 1"),
    ("alpha zero", "alpha = 0.25", "alpha = 0", "verify.alpha", "must be > 0"),
    ("unknown estimator", 'estimator = "cvar"', 'estimator = "guess"', "verify.estimator", "must be one of"),
    (
        "bad manoeuvre name",
        "[manoeuvres.gentle]",
        '[manoeuvres."gen-tle"]',
        "manoeuvres.gen-tle",
        "not a valid PRISM identifier",
    ),
    ("reserved manoeuvre name", "[manoeuvres.gentle]", "[manoeuvres.module]", "manoeuvres.module", "reserved"),
    ("unknown parameter", 'parameter = "q_gen"', 'parameter = "q_x"', "manoeuvres.gentle.parameter", "does not define"),
    ("bad parameter name", "[parameters.q_agg]", '[parameters."1q"]', "parameters.1q", "not a valid PRISM identifier"),
    ("unknown model", 'model = "uav_delivery"', 'model = "submarine"', "scenario.model", "unknown model"),
    ("bad scenario name", 'name = "tiny"', 'name = "a\\nb"', "scenario.name", "not a valid name"),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_invalid_field_names_file_line_field(tmp_path, case):
    desc, old, new, field, fragment = case[:5]
    anchor = case[5] if len(case) > 5 else new
    text = _replace(BASE, old, new)
    if desc == "bad parameter name":
        text = text.replace('parameter = "q_agg"', 'parameter = "1q"')
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    assert err.field == field
    assert fragment in err.message
    expected_line = next(i for i, line in enumerate(text.splitlines(), 1) if anchor in line)
    assert err.line == expected_line
    msg = str(err)
    assert msg.startswith(f"{path}:{expected_line}: field '{field}': ")


def test_unknown_section_is_rejected(tmp_path):
    path = tmp_path / "extra.toml"
    path.write_text(BASE + "\n[grdi]\nwidth = 3\n")
    with pytest.raises(ScenarioError, match=r"unknown section \[grdi\]") as info:
        load_scenario(path)
    assert info.value.line == len(BASE.splitlines()) + 2


NO_PRIOR = BASE.replace("prior = { alpha = 2, beta = 20 }", "", 1)


@pytest.mark.parametrize(
    "text, shown",
    [
        (BASE + '\n["a\\nb"]\nx = 1\n', "unknown section [a\\nb]"),  # a section
        (NO_PRIOR + '\n[parameters.q_gen.prior]\n"c\\td\\u2028" = 1\n', "unknown key(s) c\\td\\u2028"),  # a key
    ],
)
def test_a_name_with_control_characters_is_echoed_on_one_line(text, shown):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, "names.toml")
    msg = str(info.value)
    assert len(msg.splitlines()) == 1 and msg.isprintable() and shown in msg, repr(msg)


def test_prior_from_mode_matches_paper():
    # the paper: MAP 7 % -> Be(2, 14); 20 % -> Be(2, 5)
    assert (prior_from_mode(0.07).alpha, prior_from_mode(0.07).beta) == (2.0, 14.0)
    assert prior_from_mode(0.20).beta == 5.0
    s = parse_scenario(BASE.replace("prior = { alpha = 2, beta = 20 }", "prior = { mode = 0.07 }"))
    assert s.parameters["q_gen"].prior.beta == 14.0


def test_mode_and_alpha_together_rejected():
    text = BASE.replace("prior = { alpha = 2, beta = 20 }", "prior = { mode = 0.07, alpha = 2 }")
    with pytest.raises(ScenarioError, match="either mode"):
        parse_scenario(text, "x.toml")


def test_default_scenario_is_valid_and_about_40_steps():
    s = load_scenario(None)
    assert s.name == "uav_delivery"
    assert 35 <= s.spec["shortest_mission"] <= 45
    assert s.damage.initial == (2, 2) and s.damage.failure_level == 8
    assert [m.cost for m in s.manoeuvres] == [25.0, 10.0]


@pytest.mark.parametrize(
    "old,new,field",
    [
        ("failure_level = 3", "failure_levle = 2", "damage.failure_levle"),
        ("[failure]\ncost = 100", "[failure]\ncots = 500", "failure.cots"),
        ("threshold = 0.9", "treshold = 0.9", "verify.treshold"),
        ("width = 3", "width = 3\nwidht = 4", "grid.widht"),
        ('model = "uav_delivery"', 'model = "uav_delivery"\nmodle = "x"', "scenario.modle"),
    ],
)
def test_typos_are_errors_not_defaults(tmp_path, old, new, field):
    text = _replace(BASE, old, new)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, "typo.toml")
    assert info.value.field == field and "unknown key" in info.value.message
    bad_line = next(i for i, l in enumerate(text.splitlines(), 1) if l.startswith(field.split(".")[-1]))
    assert info.value.line == bad_line


def test_failure_must_be_a_table():
    text = "failure = 500\n" + BASE.replace("[failure]\ncost = 100\n", "")
    with pytest.raises(ScenarioError, match="must be a table"):
        parse_scenario(text, "x.toml")


def test_move_is_not_a_uav_field():
    text = _replace(BASE, "cost = 25", "cost = 25\nmove = 2")
    with pytest.raises(ScenarioError, match="one cell per step"):
        parse_scenario(text, "x.toml")


@pytest.mark.parametrize("name", ["hit_north", "nofly_east", "collide_g_up", "own", "intruder"])
def test_generated_names_are_reserved(name):
    text = _replace(BASE, "[parameters.q_agg]", f"[parameters.{name}]").replace(
        'parameter = "q_agg"', f'parameter = "{name}"'
    )
    with pytest.raises(ScenarioError, match="reserved"):
        parse_scenario(text, "x.toml")


def test_two_manoeuvres_may_share_a_parameter():
    from twinguard.generator import render_model

    text = _replace(BASE, 'parameter = "q_agg"', 'parameter = "q_gen"').replace(
        "[parameters.q_agg]\nprior = { alpha = 2, beta = 8 }\n", ""
    )
    prism = render_model(parse_scenario(text, "x.toml"))
    assert prism.count("const double q_gen;") == 1


def test_a_bundled_name_wins_over_a_folder_or_file_of_that_name(tmp_path, monkeypatch):
    from twinguard.generator.scenario import models_dir, resolve_scenario_path

    monkeypatch.chdir(tmp_path)
    (tmp_path / "uav_delivery").mkdir()
    (tmp_path / "paper_map").write_text("not a scenario")
    assert resolve_scenario_path("uav_delivery") == models_dir() / "uav_delivery.toml"
    assert resolve_scenario_path("paper_map") == models_dir() / "paper_map.toml"
    with pytest.raises(ScenarioError, match="this is a folder"):
        resolve_scenario_path("./uav_delivery")
    (tmp_path / "mine.toml").write_text("x")
    assert resolve_scenario_path("mine.toml") == Path("mine.toml")  # a path is that file
