"""Scenario errors through the command line: exit code 2, the field named, no traceback."""

from __future__ import annotations

import re

import pytest
from click.testing import CliRunner

from tests.generator.test_collision_scenario import BAD
from tests.generator.test_scenario_validation import BASE, CASES, _replace
from tests.support import collision_toml
from twinguard.verifier.cli import main


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_verify_names_the_field(tmp_path, case):
    desc, old, new, field, fragment = case[:5]
    text = _replace(BASE, old, new)
    if desc == "bad parameter name":
        text = text.replace('parameter = "q_agg"', 'parameter = "1q"')
    path = tmp_path / "bad.toml"
    path.write_text(text)
    result = CliRunner().invoke(main, ["verify", str(path)])
    assert result.exit_code == 2, result.output
    assert f"field '{field}'" in result.output
    assert "Traceback" not in result.output


@pytest.mark.parametrize("kw,field,fragment", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_verify_names_the_encounter_field(tmp_path, kw, field, fragment):
    path = tmp_path / "bad.toml"
    path.write_text(collision_toml(**kw))
    result = CliRunner().invoke(main, ["verify", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert f"field '{field}'" in result.output and "Traceback" not in result.output


def test_toml_syntax_error_has_line_and_column(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text(BASE.replace("width = 3", "width = = 3"))
    result = CliRunner().invoke(main, ["generate", str(path), "-o", str(tmp_path)])
    assert result.exit_code == 2
    line = next(i for i, l in enumerate(path.read_text().splitlines(), 1) if "width" in l)
    assert re.search(rf"broken.toml:{line}:\d+: invalid TOML", result.output), result.output


def test_missing_scenario_file_exit_2():
    result = CliRunner().invoke(main, ["verify", "no/such/file.toml"])
    assert result.exit_code == 2
    assert "no such scenario file" in result.output
