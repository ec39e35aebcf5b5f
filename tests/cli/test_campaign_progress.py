"""A campaign's progress is the steps flown inside its missions (issue 24, item 14): the bar's
length is the expected steps of all missions, each sized as the monitor's bar is
(generator.uav.remaining_mission), and off a terminal a line comes at the first step -- before the
first mission ends -- and then about one per twentieth of the work, plus one per finished mission."""

from __future__ import annotations

import json
import os
import re

import pytest
from click.testing import CliRunner

from tests.cli.test_exit_codes_progress import ANSI, _on_a_terminal
from tests.support import write_scenario
from twinguard.verifier.campaign import Progress
from twinguard.verifier.cli import main

LINE = re.compile(r"\[twinguard\] 4 missions of tiny, steps (\d+)/(\d+): (\d+)/4 missions done")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_scenario(tmp_path_factory.mktemp("cprog"), name="tiny", true_gen=0.05, true_agg=0.1)


def _flown(folder) -> list[int]:
    doc = json.loads((folder / "campaign.json").read_text())
    return [int(m["steps"]) for m in doc["missions"]]


def test_off_a_terminal_lines_inside_missions_sized_to_the_steps(tiny, tmp_path):
    from twinguard.generator import load_scenario

    out = tmp_path / "c"
    r = CliRunner().invoke(
        main,
        ["campaign", str(tiny), "--runs", "4", "--workers", "0", "--no-html", "-o", str(out)],
        catch_exceptions=False,
    )
    assert r.exit_code in (0, 5), r.output
    lines = [LINE.search(x) for x in r.stderr.splitlines() if "missions of tiny" in x]
    assert all(lines) and lines
    flown = _flown(out)
    shortest = load_scenario(str(tiny)).spec["shortest_mission"]
    first = lines[0]
    # the first line is at the first step, while no mission has ended; the total is every mission's
    # expected length (the shortest mission before any flew), never 4 x the step cap
    assert (int(first[1]), int(first[3])) == (1, 0)
    assert int(first[2]) == 4 * shortest < 4 * 200
    # the counts never go back, and end at the steps all missions flew, the total with them
    steps = [int(m[1]) for m in lines]
    assert steps == sorted(steps) and steps[-1] == sum(flown) == int(lines[-1][2])
    # one line per finished mission, and not more than about 20 others (one a 1/20 of the work)
    ends = [m for m in lines if "; seed " in m.string]
    assert len(ends) == 4 and len(lines) - len(ends) <= 20 + 1


def test_off_a_terminal_a_long_campaign_prints_about_twenty_step_lines(tiny, tmp_path):
    # 12 missions of 4 steps: 48 steps, so a line at the first step and then one each 3 steps
    out = tmp_path / "c"
    r = CliRunner().invoke(main, ["campaign", str(tiny), "--runs", "12", "--workers", "0", "--no-html", "-o", str(out)])
    assert r.exit_code in (0, 5), r.output
    text = [x for x in r.stderr.splitlines() if "missions of tiny, steps" in x and "; seed " not in x]
    total = sum(_flown(out))
    assert total == 48 and 1 < len(text) <= 20 + 1  # not one a step (48)


def test_on_a_terminal_the_bar_counts_steps_and_ends_full(tiny, tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("NO_COLOR", "FORCE_COLOR", "TERM")}
    env.update(TERM="xterm", COLUMNS="160", NO_COLOR="1")
    out = tmp_path / "c"
    text = _on_a_terminal(["campaign", str(tiny), "--runs", "3", "--workers", "0", "--no-html", "-o", str(out)], env)
    n = sum(_flown(out))
    plain = ANSI.sub("", text)
    assert re.search(rf"3 missions of tiny, steps .* {n}/{n}\b", plain), plain
    assert "[twinguard] 3 missions" not in plain  # a bar, not lines


def test_progress_counts_each_mission_once_and_never_backwards():
    p = Progress(total=2)
    p.mission("a", 0, 10)
    p.mission("b", 0, 10)
    assert (p.steps, p.expected) == (0, 20)
    p.mission("a", 3, 12)  # a detour: a grows
    assert (p.steps, p.expected) == (3, 22)
    p.mission("a", 1, 12)  # flown again after its worker died: counted once, not backwards
    assert (p.steps, p.expected) == (3, 22)
    p.mission("a", 7, 0, over=True)  # over at 7 steps: what it flew
    p.mission("b", 2, 9)
    assert (p.steps, p.expected) == (9, 16) and p.flown("a") == 7
