"""The "Explanation" section of the reports (reports/explanation.py): drawn from every explanation
file of a run folder, as tables of paths and critical states, with the heat map on the grid for
the UAV model and tables alone for other models; re-rendering gives the same bytes; a file that is
not an explanation becomes a note, never a failed page; a folder without one renders as before."""

from __future__ import annotations

import json
import re
import shutil

import pytest
from click.testing import CliRunner

from tests.support import collision_toml, write_scenario
from twinguard.reports import render_run
from twinguard.verifier.cli import main

TINY = dict(width=3, height=3, targets=((2, 2),), failure_level=3, prior_gen=(2, 20), prior_agg=(2, 8))


def cli(*args):
    r = CliRunner().invoke(main, [str(a) for a in args])
    assert r.exit_code in (0, 1, 3, 5, 6), r.output
    return r


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("explanation-report")
    scenario = write_scenario(root, threshold=0.99, true_gen=0.1, true_agg=0.3, **TINY)
    cli("verify", scenario, "--out", root / "v")
    cli("monitor", scenario, "--seed", 1, "--steps", 3, "--out", root / "m", "--no-html")
    cli("explain", root / "m", "--step", 1)
    cli("explain", root / "m", "--step", 2)
    cli("report", root / "m")
    encounter = root / "encounter.toml"
    encounter.write_text(collision_toml())
    cli("verify", encounter, "--out", root / "e")
    return root


def _snapshot(d):
    files = [d / "report.html", d / "report.md", *sorted((d / "figures").iterdir())]
    return {p.name: p.read_bytes() for p in files}


def test_the_verify_page_shows_paths_critical_states_heat_map_and_witness(runs):
    d = runs / "v"
    doc = json.loads((d / "explanation.json").read_text())
    page = (d / "report.html").read_text()
    assert '<a href="#explanation">Explanation</a>' in page and '<section id="explanation">' in page
    section = page[page.index('<section id="explanation">') : page.index("</section>", page.index('id="explanation"'))]
    assert section.count("<tr>") == 1 + len(doc["paths"]) + 1 + len(doc["critical_states"]["listed"])
    assert "critical_explanation.svg" in section and (d / "figures" / "critical_explanation.svg").is_file()
    assert doc["witness"]["confirmed"] and "confirmed by Storm" in section
    assert 'href="explanation.json"' in page  # linked, and listed with the run's files
    md = (d / "report.md").read_text()
    assert "## Explanation" in md and md.count("| 1 |") >= 1 and "Witness: On these" in md


def test_other_models_get_tables_and_no_grid(runs):
    d = runs / "e"
    page = (d / "report.html").read_text()
    assert '<section id="explanation">' in page and "Critical states" in page
    assert not list((d / "figures").glob("critical_*.svg"))


def test_the_mission_page_shows_each_step_explained(runs):
    d = runs / "m"
    page = (d / "report.html").read_text()
    assert re.findall(r"<h3>Step t = (\d+)", page) == ["1", "2"]
    assert (d / "figures" / "critical_explanation_t1.svg").is_file()
    assert "### Step t = 1" in (d / "report.md").read_text()


@pytest.mark.parametrize("kind", ["v", "m", "e"])
def test_rerendering_with_explanations_is_byte_identical(runs, kind, tmp_path):
    d = tmp_path / kind
    shutil.copytree(runs / kind, d)
    before = _snapshot(d)
    render_run(d)
    assert _snapshot(d) == before


def test_a_broken_explanation_becomes_a_note(runs, tmp_path):
    d = tmp_path / "m"
    shutil.copytree(runs / "m", d)
    (d / "explanation-t7.json").write_text('{"schema": "twinguard.other/1"}\n')
    (d / "explanation-t8.json").write_text("not json")
    render_run(d)
    page = (d / "report.html").read_text()
    assert "explanation-t7.json has schema" in page and "explanation-t8.json not shown" in page
    assert re.findall(r"<h3>Step t = (\d+)", page) == ["1", "2"]


def test_a_folder_without_explanations_has_no_section(runs, tmp_path):
    d = tmp_path / "v"
    shutil.copytree(runs / "v", d)
    (d / "explanation.json").unlink()
    shutil.rmtree(d / "figures")
    render_run(d)
    page = (d / "report.html").read_text()
    assert 'id="explanation"' not in page and "explanation.json" not in page
    assert not (d / "figures" / "critical_explanation.svg").exists()
    assert "## Explanation" not in (d / "report.md").read_text()
