"""Rendering: golden PRISM files, no stormpy needed, sandboxing, identifier checks."""

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support import scenario_toml
from twinguard.generator import parse_scenario, read_settings, render_model, render_properties, scenario_settings
from twinguard.verifier.core.errors import ModelError, TemplateError

GOLDEN = Path(__file__).parent / "golden"

# name -> scenario keyword arguments (the same scenarios pin their built sizes in tests/verifier)
GOLDEN_SCENARIOS = {
    "tiny": dict(name="tiny"),
    "detour": dict(
        name="detour",
        width=4,
        height=3,
        targets=((3, 0), (0, 2)),
        no_fly=((1, 0), (1, 1)),
        initial=(1, 0),
        failure_level=4,
        failure_cost=0,
    ),
}


def golden_scenario(name):
    return parse_scenario(scenario_toml(**GOLDEN_SCENARIOS[name]), f"{name}.toml")


@pytest.mark.parametrize("name", sorted(GOLDEN_SCENARIOS))
def test_rendered_prism_matches_golden(name):
    text = render_model(golden_scenario(name))
    assert text == (GOLDEN / f"{name}.prism").read_text(), (
        f"rendering of {name} changed; if intended, regenerate with "
        f"`python -m tests.generator.regen_golden` and review the diff"
    )


def test_rendering_needs_no_stormpy():
    code = (
        "import sys; from generator import load_scenario, render_model; "
        "t = render_model(load_scenario(None)); "
        "assert 'const double q_gen;' in t; assert 'stormpy' not in sys.modules, 'stormpy imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).parents[2])


def test_parameters_stay_undefined_and_structure_is_concrete():
    text = render_model(golden_scenario("tiny"))
    assert "const double q_gen;" in text and "const double q_agg;" in text
    # no other undefined constant without a default: every structural value is written out (the
    # costs are undefined for PRISM's -const, with twinguard's default on their line)
    consts = [l for l in text.splitlines() if l.startswith("const ") and "=" not in l and "//" not in l]
    assert consts == ["const double q_gen;", "const double q_agg;"]


@pytest.mark.parametrize("width, height, target", [(4, 1, (3, 0)), (1, 3, (0, 2))])
def test_a_grid_one_cell_high_or_wide_has_no_one_value_coordinate(width, height, target):
    # the moves along it assign it, and Storm misbuilds an assigned variable of range [0..0]
    text = render_model(parse_scenario(scenario_toml(width=width, height=height, targets=(target,)), "line.toml"))
    assert f"x : [0..{max(width - 1, 1)}] init 0;" in text and f"y : [0..{max(height - 1, 1)}] init 0;" in text
    assert "[0..0]" not in text


def test_multilinear_every_probability_is_degree_one():
    text = render_model(golden_scenario("detour"))
    for line in text.splitlines():
        if "->" in line:
            rhs = line.split("->", 1)[1]
            assert "*q_" not in rhs and "q_gen*" not in rhs and "q_agg*" not in rhs and "^" not in rhs, line


@pytest.mark.parametrize("name, failure", [("tiny", 100), ("detour", 0)])
def test_costs_are_named_constants_with_the_scenario_values(name, failure):
    # issue 24, item 17: the costs were literals in every reward item
    text = render_model(golden_scenario(name))
    consts = [l for l in text.splitlines() if l.startswith("const ") and "//" in l]
    assert consts == [
        "const double cost_gentle; // twinguard-default: 25",
        "const double cost_aggressive; // twinguard-default: 10",
        f"const double failure_cost; // twinguard-default: {failure}",
    ]
    rewards = text.split('rewards "cost"')[1].split("endrewards")[0]
    items = [line.split(":", 1)[1].strip() for line in rewards.strip().splitlines()]
    assert items and all(i.startswith(("cost_", "failure_cost")) for i in items), items  # no literal cost
    assert sum(i.startswith("failure_cost*q_") for i in items) == 10  # charged at 0 too: a sweep can raise it


def test_properties_file():
    s = golden_scenario("tiny")
    props = render_properties(s)
    assert 'Pmax=? [ !"crash" U "goal" ]' in props
    assert 'R{"cost"}min=? [ F "done" ]' in props
    # only =? queries (PRISM rejects Storm's Pmax>=p, Storm rejects PRISM's Pmax=? [..] >= p)
    queries = [
        line for line in props.splitlines() if line and not line.startswith("//") and not line.startswith("const")
    ]
    assert queries and all("=?" in q for q in queries), queries
    assert ">=" not in "".join(queries)
    assert f"const double threshold = {s.verify.threshold!r};" in props


def test_properties_file_carries_the_scenario_settings(tmp_path):
    s = golden_scenario("tiny")
    path = tmp_path / "tiny.props"
    path.write_text(render_properties(s))
    got = read_settings(path)
    want = scenario_settings(s)
    assert got.threshold == s.verify.threshold
    assert got.values == want.values and set(got.values) == set(s.parameters)  # exact: repr round-trips


def test_a_robust_scenario_writes_the_cvar_point_values(tmp_path):
    """A scenario whose [verify] estimator is robust plans over a box; the point values its
    properties file carries (and verify reports beside the box) are the CVaR ones."""
    from twinguard.verifier.core import risk

    text = scenario_toml(estimator="robust", alpha=0.2)
    robust = scenario_settings(parse_scenario(text, "robust.toml"))
    cvar = scenario_settings(parse_scenario(scenario_toml(estimator="cvar", alpha=0.2), "cvar.toml"))
    assert robust.values == cvar.values and robust.how == cvar.how
    assert robust.values["q_gen"] == risk.cvar(risk.Beta(2, 20), 0.2)
    path = tmp_path / "robust.props"
    path.write_text(render_properties(parse_scenario(text, "robust.toml")))
    assert read_settings(path).values == robust.values


def test_properties_settings_of_other_files_are_ignored(tmp_path):
    path = tmp_path / "mine.props"
    path.write_text("// twinguard-setting: q_gen = 0.5\nconst double threshold = 0.3;\nPmax=? [F \"goal\"];\n")
    assert read_settings(path) is None  # not written by twinguard: its comments mean nothing


@pytest.mark.parametrize(
    "line, message",
    [
        ("// twinguard-setting: q_gen = 1.5  (given)", "not a probability"),
        ("// twinguard-setting: q_gen = nan  (given)", "not a probability"),
        ("const double threshold = 0.9x;", "not a probability"),
        ("// twinguard-setting: 9q = 0.5  (given)", "not a PRISM identifier"),
    ],
)
def test_broken_settings_name_the_line(tmp_path, line, message):
    path = tmp_path / "tiny.props"
    path.write_text(f"// twinguard: properties of scenario \"tiny\"\n// x\n{line}\n")
    with pytest.raises(ModelError, match=message) as e:
        read_settings(path)
    assert e.value.file == str(path) and e.value.line == 3


def test_invalid_identifier_refused_even_without_validation():
    s = golden_scenario("tiny")
    bad = dataclasses.replace(s.manoeuvres[0], name="x; module evil")
    s = dataclasses.replace(s, manoeuvres=(bad,) + s.manoeuvres[1:])
    with pytest.raises(TemplateError, match="not a valid PRISM identifier"):
        render_model(s)


def test_template_sandbox_blocks_unsafe_access(tmp_path):
    (tmp_path / "uav_delivery.prism.j2").write_text("{{ name.__class__.__mro__[1].__subclasses__() }}")
    with pytest.raises(TemplateError, match="unsafe"):
        render_model(golden_scenario("tiny"), template_dir=tmp_path)


def test_template_missing_value_is_an_error(tmp_path):
    (tmp_path / "uav_delivery.prism.j2").write_text("mdp {{ no_such_value }}")
    with pytest.raises(TemplateError, match="no_such_value"):
        render_model(golden_scenario("tiny"), template_dir=tmp_path)


@pytest.mark.parametrize(
    "first, second, what",
    [
        ("// twinguard-setting: q_agg = 0.1  (given)", "// twinguard-setting: q_agg = 0.2  (given)", "q_agg"),
        ("// twinguard-setting: q_agg = 0.1  (given)", "// twinguard-setting: q_agg = 0.1  (given)", "q_agg"),
        ("const double threshold = 0.9;", "const double threshold = 0.5;", "the threshold"),
    ],
)
def test_a_setting_given_twice_is_refused_naming_both_lines(tmp_path, first, second, what):
    """Issue 24 item 7: the last of two lines was used silently. Two lines for one setting are
    refused (even with the same value), naming the file and both lines."""
    path = tmp_path / "tiny.props"
    path.write_text(
        "// twinguard: properties of scenario \"tiny\"\n"
        f"{first}\n// twinguard-setting: q_gen = 0.05  (given)\n// x\n{second}\n"
    )
    with pytest.raises(ModelError, match=rf"{what} is set twice, on lines 2 and 5") as e:
        read_settings(path)
    assert e.value.file == str(path) and e.value.line == 5
