"""A robust mission with the plans' value iteration on the states ahead (the default) against the
same mission with it over the whole model (RobustPlanner.on_ahead = False, the route before): the
same steps, states, actions, policies, verdicts and alerts for a seed, the certified bounds of each
step overlapping, and the states ahead a strict subset of the model at some step (the restriction
did something)."""

from __future__ import annotations

import json

import numpy as np

from tests.support import TINY_GRID, scenario_toml
from twinguard.generator import parse_scenario
from twinguard.verifier.monitor import Mission, MissionModel, MonitorOptions
from twinguard.verifier.monitor.plan import robust_planner


def _fly(mm: MissionModel, path, on_ahead: bool, seed: int) -> list[dict]:
    planner = robust_planner(mm)
    planner.on_ahead = on_ahead
    opts = MonitorOptions(seed=seed, steps=12, true_q=mm.scenario.true_values(), estimator="robust", credibility=0.9)
    Mission(mm, opts.resolve(mm.scenario, mm.parameters), path).run()
    records = [json.loads(x) for x in path.read_text().splitlines()]
    return [r for r in records if r["kind"] == "step" and r.get("plan")]


def _overlap(a: dict, b: dict) -> bool:
    return a["lower"] <= b["upper"] and b["lower"] <= a["upper"]


def test_a_robust_mission_on_the_states_ahead_flies_as_over_the_whole_model(tmp_path):
    s = parse_scenario(
        scenario_toml(
            **TINY_GRID,
            true_gen=0.3,
            true_agg=0.4,
        ),
        str(tmp_path / "t.toml"),
    )
    mm = MissionModel(s, tmp_path / "work")
    for seed in (1, 4):
        ahead = _fly(mm, tmp_path / f"ahead{seed}.jsonl", True, seed)
        whole = _fly(mm, tmp_path / f"whole{seed}.jsonl", False, seed)
        assert len(ahead) == len(whole) > 1
        for a, w in zip(ahead, whole):
            assert (a["t"], a["state"], a["decision"]) == (w["t"], w["state"], w["decision"])
            pa, pw = a["plan"], w["plan"]
            for k in ("verdict", "policy", "certificate_ok"):
                assert pa[k] == pw[k], (a["t"], k)
            assert (a.get("alert") or {}).get("kind") == (w.get("alert") or {}).get("kind")
            for k in ("safety", "expected_cost_to_go", "max_safety"):
                assert _overlap(pa[k], pw[k]), (a["t"], k, pa[k], pw[k])
    planner = robust_planner(mm)
    restricted = planner._restricted.values()  # the structures of the last states ahead
    assert any(int(st.within.sum()) < int((~mm.engine.am.done).sum()) for st in restricted if st.within is not None)
    assert all(np.all(st.within <= ~mm.engine.am.done) for st in restricted if st.within is not None)
