"""The policy maps a mission writes beside its log (issue 24, item 11): policy_final.json is the
policy of the last planned step *from that step's state* -- its ``initial`` is that state, and the
map has decisions at the state's target and damage levels, which the report draws -- not the
mission's start (which left the engine's map, planned only for the states ahead, blank)."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from tests.support import write_scenario
from twinguard.verifier.cli import main


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    return write_scenario(tmp_path_factory.mktemp("maps"), name="maps", true_gen=0.05, true_agg=0.1)


def _fly(scenario, out, *extra):
    r = CliRunner().invoke(main, ["monitor", str(scenario), "--seed", "3", "-o", str(out), *extra])
    assert r.exit_code in (0, 1, 5, 6), r.output
    records = [json.loads(x) for x in (out / "mission.jsonl").read_text().splitlines()]
    return [x for x in records if x["kind"] == "step"]


def _decisions_at(doc: dict, where: dict) -> int:
    """Rows of the map at the target count and damage levels of ``where`` (the panel drawn as now)."""
    names = doc["variables"][:-1]
    keys = ("k", "z1", "z2")
    return sum(1 for row in doc["states"] if all(row[names.index(k)] == where[k] for k in keys))


@pytest.mark.parametrize("planner", ["engine", "storm"])
def test_the_final_map_is_the_last_planned_step_s_policy_from_its_state(scenario, tmp_path, planner):
    out = tmp_path / planner
    steps = _fly(scenario, out, "--planner", planner)
    planned = [s for s in steps if s.get("plan")]
    last = planned[-1]
    assert last["t"] > 0, "the mission must plan beyond its start for this test to mean something"
    final = json.loads((out / "policy_final.json").read_text())
    assert final["initial"] == last["state"]
    assert final["objective"].endswith(f"at t={last['t']}")
    assert _decisions_at(final, last["state"]) > 0  # the panel of the current damage is not blank
    first = json.loads((out / "policy_t0.json").read_text())
    assert first["initial"] == steps[0]["state"]
    html = (out / "report.html").read_text()
    where = ", ".join(f"{k}={v}" for k, v in last["state"].items())
    assert f"Policy map at the last planned step ({final['objective']}; state {where})" in html


def test_a_new_log_in_an_earlier_missions_folder_removes_its_maps_and_step_explanations(scenario, tmp_path):
    """An earlier mission's policy_final.json and explanation-tN.json beside a log that is gone were
    kept: explain/evaluate --step, the reports and the live page then took them for the new
    mission's steps with the same number. A new log clears them (and says so); a resume keeps them."""
    out = tmp_path / "run"
    _fly(scenario, out)
    (out / "explanation-t30.json").write_text("{}")  # e.g. `twinguard explain run --step 30`
    earlier_final = (out / "policy_final.json").read_text()
    (out / "mission.jsonl").unlink()
    r = CliRunner().invoke(main, ["monitor", str(scenario), "--seed", "4", "--steps", "1", "-o", str(out)])
    assert r.exit_code in (0, 1, 5, 6), r.output
    assert "removed explanation-t30.json, policy_final.json, policy_t0.json" in r.stderr
    assert not (out / "explanation-t30.json").exists()
    assert (out / "policy_final.json").read_text() != earlier_final  # the new mission's own, written at its end
    before = {p.name: p.read_bytes() for p in out.glob("policy_*.json")}
    r = CliRunner().invoke(main, ["monitor", str(scenario), "--seed", "4", "--steps", "1", "-o", str(out), "--resume"])
    assert r.exit_code in (0, 1, 5, 6), r.output
    assert "removed" not in r.stderr
    assert {p.name: p.read_bytes() for p in out.glob("policy_*.json")} == before
