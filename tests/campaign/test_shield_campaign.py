"""The shield's guarantee on the paper mission: a campaign of the adversarial pilot (it proposes the
action of least safety at every step) has a crash rate whose Wilson interval is consistent with
<= 1 - p, and every mission's records follow the shield's rule. Two missions in the default run; a
larger campaign under the ``slow`` marker."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from tests.monitor.test_shield import check_rule
from twinguard.generator.scenario import models_dir
from twinguard.verifier.cli import main


def _campaign(out: Path, runs: int, workers: int) -> dict:
    args = ["campaign", str(models_dir() / "paper_cvar.toml"), "--pilot", "adversarial"]
    args += ["--runs", str(runs), "--workers", str(workers), "--out", str(out), "-q", "--no-html"]
    r = CliRunner().invoke(main, args)
    assert r.exit_code != 2 and (out / "campaign.json").is_file(), r.output
    return json.loads((out / "campaign.json").read_text())


def _check(out: Path, doc: dict) -> None:
    p = doc["settings"]["threshold"]
    assert doc["settings"]["pilot"] == "adversarial"
    crash = doc["crash_rate"]
    assert crash["n"] == doc["runs"] and crash["ci95"][0] <= 1 - p, crash
    blocked = 0
    for seed in doc["seeds"]:
        recs = [json.loads(x) for x in (out / f"mission-seed{seed}.jsonl").read_text().splitlines()]
        steps = [r for r in recs if r.get("kind") == "step"]
        check_rule(steps, p)
        blocked += sum(r["shield"]["blocked"] for r in steps)
    assert blocked > 0  # the adversarial pilot's proposals are blocked on the paper mission


def test_an_adversarial_pilots_crash_rate_is_within_the_guarantee(tmp_path):
    out = tmp_path / "campaign"
    _check(out, _campaign(out, runs=2, workers=0))


@pytest.mark.slow
def test_an_adversarial_pilots_crash_rate_is_within_the_guarantee_at_scale(tmp_path):
    out = tmp_path / "campaign"
    _check(out, _campaign(out, runs=40, workers=2))
