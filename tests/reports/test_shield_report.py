"""The Shield part of a mission report (``monitor --pilot``): the blocked proposals listed as the log
holds them, the budget-over-time plot and the blocked proposals on the map, both deterministic; a
mission flown without a pilot has neither."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from click.testing import CliRunner

from tests.monitor.test_monitor import MISSION
from tests.support import write_scenario
from twinguard.reports import figures
from twinguard.verifier.cli import main


def _steps(run: Path) -> list[dict]:
    recs = [json.loads(x) for x in (run / "mission.jsonl").read_text().splitlines()]
    return [r for r in recs if r.get("kind") == "step"]


@pytest.fixture(scope="module")
def flown(tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("shield-report")
    scen = write_scenario(base, **MISSION)
    out = {}
    for name, extra in {"shielded": ["--pilot", "adversarial"], "plain": []}.items():
        run = base / name
        r = CliRunner().invoke(main, ["monitor", str(scen), "--seed", "1", "--log", str(run / "mission.jsonl"), *extra])
        assert r.exit_code in (0, 1, 5, 6), r.output
        out[name] = run
    return out


def test_the_report_lists_every_blocked_proposal(flown):
    run = flown["shielded"]
    steps = _steps(run)
    blocked = [r for r in steps if r["shield"]["blocked"]]
    assert blocked, "the adversarial pilot gets blocked on this mission"
    page = (run / "report.html").read_text()
    section = page[page.index('<section id="shield">') : page.index("</section>", page.index('<section id="shield">'))]
    assert f"Blocked proposals ({len(blocked)})" in section
    # the state cell is a td.state, kept on one line as the Steps table's (the browser test of
    # test_html_report checks that rule); it wrapped like theirs did
    rows = re.findall(r'<tr><td class="n">(\d+)</td><td class="state"><code>[^<]*</code></td><td>([^<]*)</td>', section)
    assert [(int(t), a) for t, a in rows] == [(r["t"], r["shield"]["proposed"]) for r in blocked]
    assert '<a href="#shield">' in page
    md = (run / "report.md").read_text()
    assert "## Shield" in md and f"### Blocked proposals ({len(blocked)})" in md
    for name in ("shield_budget", "shield_map"):
        assert (run / "figures" / f"{name}.svg").is_file()
        assert f'src="figures/{name}.svg"' in page


def test_a_mission_without_a_pilot_has_no_shield_section(flown):
    run = flown["plain"]
    page = (run / "report.html").read_text()
    assert 'id="shield"' not in page and "## Shield" not in (run / "report.md").read_text()
    assert not (run / "figures" / "shield_budget.svg").exists()


def test_the_shield_figures_are_byte_identical_when_drawn_again(flown, tmp_path):
    run = flown["shielded"]
    steps = _steps(run)
    header = json.loads((run / "mission.jsonl").read_text().splitlines()[0])
    for name, draw in {
        "shield_budget": lambda p: figures.shield_budget(steps, p, threshold=MISSION["threshold"]),
        "shield_map": lambda p: figures.shield_map(steps, header["scenario_context"], p),
    }.items():
        a, b = draw(tmp_path / "a" / f"{name}.svg"), draw(tmp_path / "b" / f"{name}.svg")
        assert a is not None and b is not None
        data = a.read_bytes()
        assert data.startswith(b"<?xml") and b"<dc:date>" not in data and b.read_bytes() == data
    assert figures.shield_map(steps, None, tmp_path / "none.svg") is None
    assert figures.shield_budget([{"t": 0}], tmp_path / "none.svg") is None
