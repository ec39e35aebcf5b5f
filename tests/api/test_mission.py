"""twinguard.fly and twinguard.Mission: a mission flown with typed settings gives the summary and
the log of ``twinguard monitor``; its log goes where it is told, else into a kept temporary folder."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

import twinguard
from twinguard.verifier.cli import main
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.missionlog import strip_volatile


def _records(log: Path) -> list[dict]:
    return [strip_volatile(json.loads(line)) for line in log.read_text().splitlines()]


def _comparable(log: Path) -> list[dict]:
    recs = _records(log)
    return [json.loads(json.dumps(r).replace(str(log.parent), "OUT")) for r in recs]


def test_fly_gives_the_command_s_summary_and_log(tiny, tmp_path):
    cli_log = tmp_path / "cli" / "mission.jsonl"
    r = CliRunner().invoke(main, ["monitor", str(tiny), "--seed", "4", "--json", "--no-html", "--log", str(cli_log)])
    result = twinguard.fly(tiny, seed=4, log=tmp_path / "api" / "mission.jsonl")
    assert result.exit_code == r.exit_code
    printed = json.loads(r.stdout)
    assert {k: v for k, v in result.to_json().items() if k != "time"} == {
        k: v for k, v in printed.items() if k != "time"
    }
    assert _comparable(result.log) == _comparable(cli_log)
    assert result.outcome == printed["outcome"] and result.steps == printed["steps"] <= 8
    assert result.alerts == printed["alerts"] and result.actual_cost == printed["actual_cost"]
    assert set(result.posteriors) == {"q_gen", "q_agg"}
    post = result.posteriors["q_gen"]
    assert post.true == 0.05 and post.error == pytest.approx(post.mean - 0.05)
    assert result.settings.seed == 4 and result.settings.to_dict() == _records(result.log)[0]["settings"]
    assert {p.name for p in result.folder.iterdir()} >= {"mission.jsonl", "policy_t0.json", "tiny.prism"}


def test_a_mission_model_flies_many_missions(tiny, tmp_path):
    mission = twinguard.Mission(tiny, folder=tmp_path / "run")
    first = mission.fly(mission.settings(seed=1), log=tmp_path / "run" / "seed1.jsonl", policy_maps=False)
    settings = mission.settings(seed=2, mode="constrained", steps=3)
    second = mission.fly(settings, log=tmp_path / "run" / "seed2.jsonl", policy_maps=False)
    assert first.settings.seed == 1 and second.settings == settings and second.steps <= 3
    again = mission.fly(settings, log=second.log, resume=True)  # a finished log is checked, not flown again
    assert again.summary == second.summary


def test_without_a_log_the_mission_goes_into_a_kept_temporary_folder(tiny):
    result = twinguard.fly(tiny, seed=0, steps=2)
    try:
        assert result.log.is_file() and result.log.name == "mission.jsonl"
        assert result.folder.name.startswith("twinguard-mission-")
        assert result.exit_code in (5, 6)  # cut by steps (an alert makes it 5)
    finally:
        shutil.rmtree(result.folder)


def test_settings_and_options_do_not_mix(tiny, tmp_path):
    mission = twinguard.Mission(tiny, folder=tmp_path / "m")
    with pytest.raises(UsageError, match="give settings or options"):
        twinguard.fly(tiny, settings=mission.settings(), seed=3, log=tmp_path / "x" / "mission.jsonl")
    finer = twinguard.MissionSettings.from_dict({**mission.settings().to_dict(), "precision": 1e-8})
    with pytest.raises(UsageError, match="differs from the model's"):
        mission.fly(finer)
    with pytest.raises(UsageError, match="--mode must be one of penalty, constrained"):
        mission.settings(mode="reckless")
