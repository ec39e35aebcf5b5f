"""MissionSettings: validated on construction (the offending field named), frozen, round-trips
through the log's header exactly (to_dict -> JSON -> from_dict), and a bad setting in a log is
refused naming the field -- by from_dict, by ``twinguard monitor --resume`` and by the API's fly."""

from __future__ import annotations

import dataclasses
import json
import pickle
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given
from hypothesis import settings as hypothesis_settings
from hypothesis import strategies as st

import twinguard
from twinguard.verifier.cli import main
from twinguard.verifier.core import options
from twinguard.verifier.core.errors import LogError
from twinguard.verifier.core.missionlog import chained, read_log, strip_internal
from twinguard.verifier.monitor import MissionSettings, MonitorOptions, SettingError

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "mission_paper_cvar_seed7.jsonl"
unit = st.floats(0.001, 0.999)


@st.composite
def settings(draw) -> MissionSettings:
    estimator = draw(st.sampled_from(options.RISK_MEASURES + (options.ROBUST,)))
    stream = draw(st.booleans())
    return MissionSettings(
        estimator=estimator,
        alpha=draw(st.floats(0.01, 1.0)),
        epsilon=draw(st.floats(0.001, 0.5)),
        threshold=draw(st.floats(0.0, 1.0)),
        mode=draw(st.sampled_from(options.MODES)),
        steps=draw(st.integers(1, 10_000)),
        precision=draw(st.floats(1e-12, 0.5)),
        sensing=draw(st.sampled_from(options.SENSING)),
        planner=draw(st.sampled_from(options.PLANNERS)),
        fast_path=draw(st.booleans()),
        gap=draw(st.floats(0.0, 1.0)),
        credibility=draw(unit) if estimator == options.ROBUST else None,
        source="stream" if stream else "simulation",
        observations=draw(st.text(min_size=1, max_size=20)) if stream else None,
        seed=draw(st.none() | st.integers(0, 2**40)) if stream else draw(st.integers(0, 2**40)),
        true_q=None if stream else draw(st.dictionaries(st.sampled_from(["q_gen", "q_agg", "q_b1"]), unit)),
    )


@hypothesis_settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(settings())
def test_settings_round_trip_through_the_log_header(s):
    logged = json.loads(json.dumps(s.to_dict()))  # as the header stores it, and reads it back
    again = MissionSettings.from_dict(logged)
    assert again == s and again.to_dict() == s.to_dict()
    assert list(again.to_dict()) == list(s.to_dict())  # the same keys in the same order
    assert pickle.loads(pickle.dumps(s)) == s  # campaigns send them to Dask workers
    assert s.differences(logged) == []


def test_the_golden_log_header_is_what_to_dict_writes():
    header = json.loads(GOLDEN.read_text().splitlines()[0])
    s = MissionSettings.from_dict(header["settings"])
    assert s.to_dict() == header["settings"]
    assert list(s.to_dict()) == [  # the order the monitor has always logged
        "estimator", "alpha", "epsilon", "threshold", "mode", "steps", "precision", "sensing",
        "planner", "fast_path", "gap", "source", "seed", "true_q",
    ]  # fmt: skip
    assert s.gap == options.DEFAULT_GAP and s.planner == options.DEFAULT_PLANNER


def test_resolve_takes_the_defaults_of_the_options_and_the_scenario(tiny):
    scenario = twinguard.load_scenario(str(tiny))
    s = MonitorOptions(seed=3).resolve(scenario, ["q_gen", "q_agg"])
    assert isinstance(s, MissionSettings)
    assert (s.gap, s.fast_path, s.planner, s.precision) == (
        options.DEFAULT_GAP,
        options.DEFAULT_FAST_PATH,
        options.DEFAULT_PLANNER,
        options.DEFAULT_PRECISION,
    )
    assert (s.steps, s.threshold, s.seed, dict(s.true_q)) == (8, 0.9, 3, {"q_gen": 0.05, "q_agg": 0.15})


@pytest.mark.parametrize(
    "change, field",
    [
        ({"mode": "reckless"}, "mode"),
        ({"steps": 0}, "steps"),
        ({"steps": True}, "steps"),
        ({"alpha": 0.0}, "alpha"),
        ({"epsilon": 0.7}, "epsilon"),
        ({"threshold": "0.9"}, "threshold"),
        ({"gap": float("nan")}, "gap"),
        ({"planner": "oracle"}, "planner"),
        ({"fast_path": "yes"}, "fast_path"),
        ({"credibility": 0.9}, "credibility"),  # not robust
        ({"seed": -1}, "seed"),
        ({"true_q": {"q_gen": 1.5}}, "true_q.q_gen"),
        ({"source": "stream"}, "observations"),
    ],
)
def test_a_bad_value_names_its_field(change, field):
    good = MissionSettings.from_dict(json.loads(GOLDEN.read_text().splitlines()[0])["settings"])
    with pytest.raises(SettingError) as e:
        dataclasses.replace(good, **change)
    assert e.value.setting == field and f"field '{field}'" in str(e.value)
    with pytest.raises(LogError) as e:
        MissionSettings.from_dict({**good.to_dict(), **change}, file="m.jsonl", line=1)
    assert str(e.value).startswith(f"m.jsonl:1: field 'settings.{field}': ")


def test_a_log_without_a_field_or_without_settings_is_refused():
    logged = MissionSettings.from_dict(json.loads(GOLDEN.read_text().splitlines()[0])["settings"]).to_dict()
    del logged["mode"]
    with pytest.raises(LogError, match="field 'settings.mode': is missing"):
        MissionSettings.from_dict(logged, file="m.jsonl", line=1)
    with pytest.raises(LogError, match="settings must be a JSON object"):
        MissionSettings.from_dict(["cvar"], file="m.jsonl", line=1)


def test_settings_are_frozen():
    s = MissionSettings.from_dict(json.loads(GOLDEN.read_text().splitlines()[0])["settings"])
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.steps = 3  # type: ignore[misc]
    with pytest.raises(TypeError):
        s.true_q["q_gen"] = 0.5  # type: ignore[index]


def _rewrite_header(log: Path, **change) -> None:
    """Edit the header's settings and write every hash again (the chain cannot see the edit)."""
    header, steps, summary, _ = read_log(log, repair=False)
    header["settings"].update(change)
    recs, prev = [], "0" * 64
    for rec in [header, *steps] + ([summary] if summary else []):
        rec = chained({k: v for k, v in strip_internal(rec).items() if k not in ("prev", "hash")}, prev)
        prev = rec["hash"]
        recs.append(json.dumps(rec) + "\n")
    log.write_text("".join(recs))


def test_a_bad_log_setting_is_refused_naming_the_field(tiny, tmp_path):
    log = tmp_path / "run" / "mission.jsonl"
    r = CliRunner().invoke(main, ["monitor", str(tiny), "--seed", "1", "--steps", "2", "--no-html", "--log", str(log)])
    assert r.exit_code in (0, 1, 5, 6), r.output
    _rewrite_header(log, mode="reckless")
    before = log.read_bytes()
    r = CliRunner().invoke(main, ["monitor", str(tiny), "--resume", "--no-html", "--log", str(log)])
    assert r.exit_code == 2
    assert f"{log}:1: field 'settings.mode': must be one of penalty, constrained, got 'reckless'" in r.stderr
    with pytest.raises(LogError, match="field 'settings.mode'"):
        twinguard.fly(tiny, log=log, resume=True)
    assert log.read_bytes() == before  # nothing appended to a refused log
