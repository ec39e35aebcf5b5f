"""Issue 14, items 10 and 11, through the command line: one exit-code rule for a flown mission (0
goal without alert, 1 crash, 5 an alert without crash, 6 unfinished without alert) and progress
that is one plain line per step off a terminal, a bar sized to the work on one, coloured verdicts
on a terminal only, ``-q`` and ``NO_COLOR`` respected."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import pytest
from click.testing import CliRunner

from tests.support import write_scenario
from twinguard.verifier.cli import main
from twinguard.verifier.core import outcomes

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
# the asset's first move in the tiny mission (from (0, 0), no damage): a valid observation line
FIRST = json.dumps({"action": "aggressive_north", "next": {"x": 0, "y": 1, "k": 0, "z1": 0, "z2": 0, "pending": 0}})


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_scenario(tmp_path_factory.mktemp("codes"), name="tiny", true_gen=0.05, true_agg=0.1)


def fly(*args):
    return CliRunner().invoke(main, ["monitor", *[str(a) for a in args], "--no-html"])


def summary_of(r) -> dict:
    return json.loads(r.stdout)


# ---------------------------------------------------------------------------------------------
# item 10: exit codes


def test_goal_without_alert_exits_0(tiny, tmp_path):
    r = fly(tiny, "--threshold", "0", "--true-q-gen", "0", "--true-q-agg", "0", "-o", tmp_path / "m", "--json")
    s = summary_of(r)
    assert s["outcome"] == "goal" and s["alerts"] == 0
    assert r.exit_code == outcomes.CLEAN == 0


def test_a_crash_exits_1(tiny, tmp_path):
    # every manoeuvre damages both panels: the wing fails at step 3, before the goal (4 steps away)
    r = fly(tiny, "--true-q-gen", "1", "--true-q-agg", "1", "-o", tmp_path / "m", "--json")
    assert summary_of(r)["outcome"] == "crash"
    assert r.exit_code == outcomes.CRASH == 1


def test_goal_with_an_alert_exits_5(tiny, tmp_path):
    r = fly(tiny, "--threshold", "1", "--true-q-gen", "0", "--true-q-agg", "0", "-o", tmp_path / "m", "--json")
    s = summary_of(r)
    assert s["outcome"] == "goal" and s["alerts"] > 0
    assert r.exit_code == outcomes.ALERTED == 5


def test_a_mission_cut_by_steps_exits_6(tiny, tmp_path):
    r = fly(tiny, "--threshold", "0", "--steps", "1", "-o", tmp_path / "m", "--json")
    s = summary_of(r)
    assert s["outcome"] == "steps_exhausted" and s["alerts"] == 0
    assert r.exit_code == outcomes.UNFINISHED == 6


@pytest.mark.parametrize("threshold, alerts, code", [("0", False, 6), ("1", True, 5)])
def test_a_paused_stream_exits_6_without_alert_and_5_with_one(tiny, tmp_path, threshold, alerts, code):
    stream = tmp_path / "obs.jsonl"
    stream.write_text(FIRST + "\n")
    r = fly(tiny, "--observations", stream, "--threshold", threshold, "-o", tmp_path / "m")
    assert "mission paused after 1 observations" in r.stdout, r.output
    assert (int(re.search(r"(\d+) alert\(s\)", r.stdout).group(1)) > 0) is alerts
    assert r.exit_code == code
    r = fly(
        tiny, "--observations", stream, "--threshold", threshold, "--log", tmp_path / "j" / "mission.jsonl", "--json"
    )
    paused = summary_of(r)
    assert paused["kind"] == "pending" and (paused["alerts"] > 0) == alerts and r.exit_code == code


def test_monitor_help_states_the_rule():
    text = CliRunner().invoke(main, ["monitor", "--help"]).output
    for line in (
        "0  the goal was reached without any alert",
        "1  the mission crashed",
        "5  no crash, but an alert",
        "6  no crash, no alert, but unfinished",
    ):
        assert line in text


# ---------------------------------------------------------------------------------------------
# item 11: progress and output


def test_off_a_terminal_each_step_is_one_line_on_stderr(tiny, tmp_path):
    r = fly(tiny, "--threshold", "0", "--true-q-gen", "0", "--true-q-agg", "0", "-o", tmp_path / "m")
    steps = [line for line in r.stderr.splitlines() if line.startswith("[twinguard] flying tiny ")]
    flown = [json.loads(x) for x in (tmp_path / "m" / "mission.jsonl").read_text().splitlines()]
    n = sum(1 for x in flown if x["kind"] == "step" and x["t"] > 0)
    assert len(steps) == n > 0
    assert [int(re.search(r" (\d+)/\d+", s).group(1)) for s in steps] == list(range(1, n + 1))
    assert "\x1b[" not in r.output  # no colour, no cursor movement off a terminal
    assert r.stdout.startswith("mission: GOAL REACHED")


def test_the_bar_is_sized_to_the_expected_mission_not_the_step_cap(tiny, tmp_path):
    # issue 24, item 14: the total is the steps flown plus the fewest left to the last target (the
    # shortest mission at the start), never the 200-step cap; a detour makes it grow
    from twinguard.generator import load_scenario
    from twinguard.generator.uav import remaining_mission

    spec = load_scenario(str(tiny)).spec
    r = fly(tiny, "--seed", 3, "--steps", 200, "-o", tmp_path / "m")
    steps = [json.loads(x) for x in (tmp_path / "m" / "mission.jsonl").read_text().splitlines()]
    steps = [x for x in steps if x["kind"] == "step"]
    totals = [int(m.group(1)) for m in re.finditer(r"\[twinguard\] flying tiny \d+/(\d+)", r.stderr)]
    assert len(totals) == len(steps) - 1 and spec["shortest_mission"] < 200
    for rec, total in zip(steps[1:], totals, strict=True):
        s = rec["state"]
        if rec["status"] == "flying":
            assert total == rec["t"] + remaining_mission(spec["context"], (s["x"], s["y"]), s["k"]), rec["t"]
        else:  # the last step's line keeps the previous length (the bar then ends full at the steps flown)
            assert total >= rec["t"]
    assert totals[0] >= spec["shortest_mission"] and max(totals) < 200


def test_quiet_keeps_alerts_and_drops_progress(tiny, tmp_path):
    r = fly(tiny, "--threshold", "1", "--true-q-gen", "0", "--true-q-agg", "0", "-o", tmp_path / "m", "-q")
    assert r.exit_code == 5
    assert "[twinguard]" not in r.stderr
    assert "ALERT t=0" in r.stderr


def test_verbose_adds_details_and_quiet_drops_stages(tiny, tmp_path):
    r = CliRunner().invoke(main, ["verify", str(tiny), "--no-html", "-o", str(tmp_path / "v"), "-v"])
    assert re.search(r"^\[twinguard\] timings: .*build \d", r.stderr, re.M), r.stderr
    r = CliRunner().invoke(main, ["verify", str(tiny), "--no-html", "-o", str(tmp_path / "w")])
    assert "[twinguard] timings" not in r.stderr and "[twinguard] drawing" not in r.stderr
    r = CliRunner().invoke(main, ["verify", str(tiny), "-o", str(tmp_path / "x")])
    assert "[twinguard] drawing the figures" in r.stderr
    r = CliRunner().invoke(main, ["verify", str(tiny), "-o", str(tmp_path / "y"), "-q"])
    assert r.stderr == "" and r.stdout.startswith("Verdict: ")


def test_quiet_and_verbose_contradict(tiny):
    r = fly(tiny, "-q", "-v")
    assert r.exit_code == 2 and "contradict" in r.output


def _on_a_terminal(args: list[str], env: dict) -> str:
    """Run twinguard with stdout and stderr on a pseudo-terminal; everything it wrote."""
    import pty

    leader, follower = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "twinguard", *args],
        stdin=subprocess.DEVNULL,
        stdout=follower,
        stderr=follower,
        env=env,
        close_fds=True,
    )
    os.close(follower)
    chunks = []
    while True:
        try:
            data = os.read(leader, 65536)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=600)
    os.close(leader)
    return b"".join(chunks).decode("utf-8", "replace")


@pytest.mark.parametrize("no_color", [False, True])
def test_on_a_terminal_a_bar_sized_to_the_work_and_colour_unless_no_color(tiny, tmp_path, no_color):
    env = {k: v for k, v in os.environ.items() if k not in ("NO_COLOR", "FORCE_COLOR", "TERM")}
    env.update(TERM="xterm", COLUMNS="120", **({"NO_COLOR": "1"} if no_color else {}))
    out = tmp_path / "m"
    text = _on_a_terminal(
        [
            "monitor",
            str(tiny),
            "--threshold",
            "0",
            "--true-q-gen",
            "0",
            "--true-q-agg",
            "0",
            "--no-html",
            "-o",
            str(out),
        ],
        env,
    )
    flown = [json.loads(x) for x in (out / "mission.jsonl").read_text().splitlines()]
    n = sum(1 for x in flown if x["kind"] == "step" and x["t"] > 0)
    plain = ANSI.sub("", text)
    assert re.search(rf"flying tiny .* {n}/{n}\b", plain), plain  # the bar ends at the steps flown, full
    assert "[twinguard] flying" not in plain  # a bar, not lines
    verdict = next(line for line in text.splitlines() if "GOAL REACHED" in line)
    coloured = re.search(r"\x1b\[[0-9;]*3[0-7]m", verdict) is not None
    assert coloured is (not no_color)
