"""Issue 24, item 13: each command's help says what the command does now -- the fields it prints,
the folders it takes, the options it has -- checked against the command itself."""

from __future__ import annotations

import json
import re

from click.testing import CliRunner

from twinguard.verifier.cli import main


def run(*args, **kw):
    return CliRunner().invoke(main, [str(a) for a in args], **kw)


def help_of(*command: str) -> str:
    r = run(*command, "--help", terminal_width=200)
    assert r.exit_code == 0, r.output
    return " ".join(r.output.split())


def test_generate_json_names_the_fields_it_prints(tmp_path):
    r = run("generate", "--json", "-o", tmp_path)
    assert r.exit_code == 0, r.output
    printed = set(json.loads(r.stdout))
    named = re.search(r"Print the written files as JSON: \{([^}]*)\}", help_of("generate"))
    assert named, help_of("generate")
    assert {f.strip().strip('"') for f in named.group(1).split(",")} == printed


def test_report_says_it_takes_campaign_and_sweep_folders():
    text = help_of("report")
    for command in ("verify", "monitor", "campaign", "sweep"):
        assert f"`twinguard {command}`" in text, command


def test_evaluate_has_no_estimator_and_its_help_names_none():
    text = help_of("evaluate")
    assert "--estimator" not in text and "estimator" not in text.lower()
    assert "instead of at the run's estimates" in text
    # the commands with an estimator keep saying a fixed q overrides it
    assert "(overrides the estimator)" in help_of("verify")


def test_scenarios_help_describes_its_table_and_its_json():
    r = run("scenarios")
    first = r.stdout.splitlines()[0].split(None, 1)
    assert r.exit_code == 0 and len(first) == 2  # a name and its description: no model column
    rows = json.loads(run("scenarios", "--json").stdout)
    assert set(rows[0]) == {"name", "model", "description", "path"}
    text = help_of("scenarios")
    assert "each name with its description" in text and "--json also gives each one's model and path" in text


def test_every_command_has_a_one_line_summary_of_its_own():
    text = run("--help", terminal_width=200).output
    commands = text.split("Commands:", 1)[1]
    summaries = dict(
        line.strip().split(None, 1) for line in commands.splitlines() if line.strip() and len(line.split()) > 1
    )
    for name, summary in summaries.items():
        # click's fallback cuts the docstring's first sentence; a summary of its own ends whole
        assert not summary.endswith("..."), (name, summary)
    assert summaries["serve"].startswith("Serve a mission, campaign or sweep folder")
