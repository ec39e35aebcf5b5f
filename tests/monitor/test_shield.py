"""The runtime shield in the loop (``--pilot``): every step's record follows the rule (who flies, the
budget carried by b * L(s') / Q_L), a pilot that proposes the planner's own decisions is never
blocked, a shielded mission resumes to the same log, and a pilot's bad input is an error naming
the file and line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

import twinguard
from tests.monitor.test_monitor import MISSION, _compare, fly, steps_of
from tests.support import write_scenario
from twinguard.generator import load_scenario
from twinguard.verifier.cli import main
from twinguard.verifier.core.errors import LogError, TwinguardError
from twinguard.verifier.core.missionlog import record_hash
from twinguard.verifier.core.options import MAX_OBSERVATION_LINE
from twinguard.verifier.monitor import Mission, MissionModel, MonitorOptions
from twinguard.verifier.monitor.shield import carried


@pytest.fixture(scope="module")
def mission_model(tmp_path_factory):
    folder = tmp_path_factory.mktemp("shield")
    path = write_scenario(folder, **MISSION)
    s = load_scenario(path)
    return path, s, MissionModel(s, folder / "work")


def check_rule(steps: list[dict], p: float) -> None:
    """What every shielded log must show, read from the records alone."""
    assert steps[0]["shield"]["budget"] == p and steps[0]["shield"]["carried_lower"] is None
    for r, nxt in zip(steps, steps[1:] + [None]):
        sh = r["shield"]
        if not r["decision"]:
            assert sh["flown"] is None and sh["allowed"] == [] and not sh["blocked"]
            if r["status"] == "crash":
                assert sh["budget"] == 0.0  # L(crash) = 0: nothing is promised there
            continue
        if sh["shortfall"] > 0:  # no action kept the budget: the safest one is flown, with an alert
            assert sh["allowed"] == [] and sh["by"] == "safest"
            assert sh["shortfall"] == pytest.approx(sh["budget"] - sh["q_lower"])
            assert sh["alert"]["kind"] == "guarantee_fell" and r["alert"] is not None
        else:
            assert sh["flown"] in sh["allowed"] and sh["q_lower"] >= sh["budget"]
        assert sh["blocked"] == (sh["proposed"] is not None and sh["proposed"] != sh["flown"])
        assert (sh["by"] == "pilot") == (sh["proposed"] == sh["flown"] and sh["shortfall"] == 0)
        if sh["by"] == "planner":
            assert sh["flown"] == r["decision"]["action"] and sh["proposed"] not in sh["allowed"]
        if sh["by"] == "safest" and sh["allowed"]:
            assert r["decision"]["action"] not in sh["allowed"]
        if nxt is not None:
            assert nxt["observation"]["action"] == sh["flown"]
            kept = min(sh["budget"], sh["q_lower"])
            assert nxt["shield"]["budget"] == carried(kept, sh["q_lower"], nxt["shield"]["carried_lower"])
            assert nxt["shield"]["budget"] <= nxt["shield"]["carried_lower"]


@pytest.mark.parametrize("pilot, seed", [("adversarial", 1), ("greedy-cost", 2), ("random", 3), ("random", 4)])
def test_every_step_follows_the_shields_rule(mission_model, tmp_path, pilot, seed):
    _, s, mm = mission_model
    steps = steps_of(fly(mm, s, tmp_path / "m.jsonl", seed=seed, pilot=pilot))
    check_rule(steps, MISSION["threshold"])
    if pilot == "adversarial":  # it proposes an action of least safety, and some get blocked
        assert any(r["shield"]["blocked"] for r in steps if r["decision"])


def test_the_random_pilot_is_seeded(mission_model, tmp_path):
    _, s, mm = mission_model
    proposals = {}
    for name, kw in {"a": {}, "b": {}, "c": {"pilot_seed": 99}}.items():
        steps = steps_of(fly(mm, s, tmp_path / f"{name}.jsonl", seed=4, pilot="random", **kw))
        proposals[name] = [r["shield"]["proposed"] for r in steps]
    assert proposals["a"] == proposals["b"] and proposals["a"] != proposals["c"]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_pilot_flying_the_planners_decisions_is_never_blocked(mission_model, tmp_path, seed):
    """The planner's own mission, proposed back to the shield line by line, is flown unchanged."""
    _, s, mm = mission_model
    own = steps_of(fly(mm, s, tmp_path / "own.jsonl", seed=seed))
    pilot = tmp_path / "pilot.jsonl"
    pilot.write_text(
        "".join(json.dumps({"t": r["t"], "action": r["decision"]["action"]}) + "\n" for r in own if r["decision"])
    )
    shielded = steps_of(fly(mm, s, tmp_path / "shielded.jsonl", seed=seed, pilot=str(pilot)))
    check_rule(shielded, MISSION["threshold"])
    assert [r["state"] for r in shielded] == [r["state"] for r in own]
    assert all(r["shield"]["by"] == "pilot" and not r["shield"]["blocked"] for r in shielded if r["decision"])


@pytest.mark.parametrize("pilot", ["random", "file", "function"])
def test_resume_from_every_prefix_rederives_the_budgets(mission_model, tmp_path, pilot):
    _, s, mm = mission_model
    function = None
    name = pilot
    if pilot == "file":
        name = str(tmp_path / "pilot.jsonl")
        Path(name).write_text(
            "".join(json.dumps({"action": a}) + "\n" for a in ["aggressive_east"] * 3 + ["gentle_north"] * 9)
        )
    elif pilot == "function":
        name = "function"

        def function(t, state, allowed):
            return allowed[-1] if t % 2 else None

    settings_ = MonitorOptions(seed=5, pilot=name).resolve(s, mm.parameters)
    full = tmp_path / "full.jsonl"
    Mission(mm, settings_, full, pilot=function).run()
    lines = full.read_text().splitlines()
    check_rule(steps_of([json.loads(x) for x in lines]), MISSION["threshold"])
    for k in range(1, len(lines)):
        log = tmp_path / f"cut{k}.jsonl"
        log.write_text("".join(x + "\n" for x in lines[:k]))
        Mission(mm, settings_, log, pilot=function).run(resume=True)
        _compare(lines, log.read_text().splitlines())


def test_resume_refuses_a_shield_record_that_does_not_follow(mission_model, tmp_path):
    _, s, mm = mission_model
    settings_ = MonitorOptions(seed=1, pilot="adversarial").resolve(s, mm.parameters)
    log = tmp_path / "m.jsonl"
    Mission(mm, settings_, log).run()
    records = [json.loads(x) for x in log.read_text().splitlines()]
    records[2]["shield"]["budget"] = records[2]["shield"]["budget"] * 0.999  # a smaller promise, rehashed
    prev = records[0]["hash"]
    for r in records[1:]:
        r["prev"] = prev
        r["hash"] = record_hash(r)
        prev = r["hash"]
    log.write_text("".join(json.dumps(r) + "\n" for r in records[:4]))
    with pytest.raises(LogError, match="shield"):
        Mission(mm, settings_, log).run(resume=True)


# -- the command line ----------------------------------------------------------------------------


def _monitor(path, tmp_path, *args, input=None):
    return CliRunner().invoke(
        main, ["monitor", str(path), "--seed", "1", "-o", str(tmp_path / "run"), "--no-html", *args], input=input
    )


@pytest.mark.parametrize(
    "line, problem",
    [
        ("not json", "not JSON"),
        ('{"act": "gentle_north"}', "unknown key(s) act"),
        ('{"t": 1}', 'missing "action"'),
        ('{"action": 3}', '"action" must be a string'),
        ('{"t": 7, "action": "gentle_north"}', '"t": 7 but this proposal is for the decision of step 1'),
        ('{"action": "fly_up"}', "action 'fly_up' is not possible at"),
        ('{"action": "' + "x" * MAX_OBSERVATION_LINE + '"}', "a proposal is one JSON object on one line"),
    ],
)
def test_a_bad_proposal_names_the_file_and_line(mission_model, tmp_path, line, problem):
    path, _, _ = mission_model
    pilot = tmp_path / "pilot.jsonl"
    pilot.write_text('{"t": 0, "action": "gentle_north"}\n' + line + "\n")
    r = _monitor(path, tmp_path, "--pilot", str(pilot))
    assert r.exit_code == 2, r.output
    assert f"{pilot}:2" in r.output and problem in r.output
    steps = [json.loads(x) for x in (tmp_path / "run" / "mission.jsonl").read_text().splitlines()][1:]
    assert len(steps) == 1 and steps[0]["shield"]["proposed"] == "gentle_north"  # step 0 stays logged


def test_the_planner_flies_on_when_the_pilots_stream_ends(mission_model, tmp_path):
    path, _, _ = mission_model
    pilot = tmp_path / "pilot.jsonl"
    pilot.write_text('{"action": "gentle_east"}\n')
    r = _monitor(path, tmp_path, "--pilot", str(pilot))
    assert r.exit_code in (0, 1, 5), r.output
    assert "ended at step 1; the planner flew on" in r.output
    steps = [json.loads(x) for x in (tmp_path / "run" / "mission.jsonl").read_text().splitlines()][1:-1]
    assert steps[0]["shield"]["proposed"] == "gentle_east"
    assert all(r["shield"]["proposed"] is None for r in steps[1:])


@pytest.mark.parametrize(
    "args, problem",
    [
        (["--pilot", "adversarial", "--pilot-seed", "3"], "pilot-seed is for the random pilot only"),
        (["--pilot", "random", "--sensing", "strain"], "pilot needs sensing exact"),
        (["--pilot", "-", "--observations", "-"], "cannot read stdin"),
        (["--pilot", "no-such-file.jsonl"], "cannot read the pilot's proposals"),
    ],
)
def test_bad_pilot_options_are_refused(mission_model, tmp_path, args, problem):
    path, _, _ = mission_model
    r = _monitor(path, tmp_path, *args, input="")
    assert r.exit_code == 2, r.output
    assert problem in r.output
    assert not (tmp_path / "run").exists()  # refused before the mission's first step: no folder left


def test_a_campaign_flies_only_built_in_pilots(mission_model, tmp_path):
    path, _, _ = mission_model
    pilot = tmp_path / "pilot.jsonl"
    pilot.write_text("")
    r = CliRunner().invoke(main, ["campaign", str(path), "--runs", "1", "--workers", "0", "--pilot", str(pilot)])
    assert r.exit_code == 2 and "fly a built-in pilot" in r.output


# -- the Python API ------------------------------------------------------------------------------


def test_fly_takes_a_pilot_function(mission_model, tmp_path):
    path, _, _ = mission_model
    seen = []

    def pilot(t, state, allowed):
        seen.append((t, dict(state), list(allowed)))
        return allowed[0] if allowed else None

    result = twinguard.fly(str(path), log=tmp_path / "run" / "mission.jsonl", seed=2, pilot=pilot)
    steps = steps_of([json.loads(x) for x in result.log.read_text().splitlines()])
    assert result.settings.pilot == "function"
    assert [t for t, _, _ in seen] == [r["t"] for r in steps if r["decision"]]
    assert all(r["shield"]["by"] == "pilot" for r in steps if r["decision"] and r["shield"]["allowed"])
    assert seen[0][1] == steps[0]["state"] and seen[0][2] == steps[0]["shield"]["allowed"]

    with pytest.raises(TwinguardError, match="proposed 'up' at step 0") as e:
        twinguard.fly(str(path), log=tmp_path / "bad" / "mission.jsonl", seed=2, pilot=lambda t, s, a: "up")
    assert e.value.exit_code == 2


def test_under_the_robust_estimator_the_shield_uses_the_box(mission_model, tmp_path):
    _, s, mm = mission_model
    steps = steps_of(fly(mm, s, tmp_path / "m.jsonl", seed=1, pilot="adversarial", estimator="robust", steps=4))
    check_rule(steps, MISSION["threshold"])
    point = steps_of(fly(mm, s, tmp_path / "p.jsonl", seed=1, pilot="adversarial", estimator="cvar", steps=1))
    # the worst case over the box is below the CVaR point's floor
    assert steps[0]["shield"]["safety_lower"] < point[0]["shield"]["safety_lower"]


def test_an_asset_that_flies_another_action_lowers_the_guarantee(mission_model, tmp_path):
    """A stream's asset that flies what the shield did not allow: the next record says so."""
    _, s, mm = mission_model
    start = steps_of(fly(mm, s, tmp_path / "start.jsonl", seed=1, pilot="adversarial", steps=1))[0]
    p = start["shield"]["safety_lower"]  # promise all the start can: only the safest actions keep it
    sh = steps_of(fly(mm, s, tmp_path / "first.jsonl", seed=1, pilot="adversarial", steps=1, threshold=p))[0]["shield"]
    other = next(a for a in mm.choices(mm.init) if a not in sh["allowed"])
    nxt = mm.quiet_outcome(mm.init, mm.choices(mm.init)[other])
    stream = tmp_path / "obs.jsonl"
    stream.write_text(json.dumps({"action": other, "next": mm.valuation(nxt)}) + "\n")
    settings_ = MonitorOptions(observations=str(stream), pilot="adversarial", steps=2, threshold=p).resolve(
        s, mm.parameters
    )
    log = tmp_path / "stream.jsonl"
    Mission(mm, settings_, log).run()
    steps = steps_of([json.loads(x) for x in log.read_text().splitlines()])
    dev = steps[1]["shield"]["deviation"]
    assert dev["action"] == other and dev["shortfall"] == pytest.approx(sh["budget"] - dev["q_lower"])
    assert steps[1]["shield"]["alert"]["kind"] == "guarantee_fell"
    assert steps[1]["shield"]["budget"] == carried(dev["q_lower"], dev["q_lower"], steps[1]["shield"]["carried_lower"])
