"""The bundled rover (models/rover.prism, products of parameters in its fast drives) flown with the
engine -- certified policy iteration, no Storm call after a mission's first solves -- gives the
mission ``--planner storm`` gives for the same seed: the same states and actions at every step,
or, where the two part, a decision the engine certifies as a tie at that step's estimates."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from twinguard.generator.scenario import models_dir
from twinguard.verifier.api.mission import Mission

ROVER = models_dir() / "rover.prism"
TWIN = models_dir() / "rover.toml"


def _steps(log: Path) -> list[dict]:
    return [r for r in map(json.loads, log.read_text().splitlines()) if r["kind"] == "step"]


@pytest.mark.parametrize("seed", [4, 11])
def test_the_rover_flown_with_the_engine_is_the_storm_planners_mission(tmp_path, seed):
    m = Mission(ROVER, folder=tmp_path / "run", twin=TWIN, constants={"N": 6})
    engine = m.model.engine
    assert engine.certifying and engine.am.has_polynomials
    logs = {}
    for planner in ("engine", "storm"):
        logs[planner] = tmp_path / "run" / f"{planner}.jsonl"
        m.fly(m.settings(seed=seed, planner=planner), log=logs[planner], policy_maps=False)
    # the engine's solves were certified (no Storm value iteration but a mission's first solves)
    assert engine.stats["certified"] >= 1 and engine.stats["storm"] <= 1, engine.stats
    mine, theirs = _steps(logs["engine"]), _steps(logs["storm"])
    assert mine and theirs
    for a, b in zip(mine, theirs):
        assert a["state"] == b["state"] and a["estimates"] == b["estimates"], a["t"]
        if a["decision"] == b["decision"]:
            continue
        # parted: both actions optimal at this step's estimates within the tie tolerance, certified
        mm = m.model
        i = mm.built.state_index(a["state"])
        rows = [mm.choices(i)[x["decision"]["action"]] for x in (a, b)]
        assert engine.tied(a["estimates"], i, rows), (a["t"], a["decision"], b["decision"])
        return
    assert len(mine) == len(theirs)
    assert [s["plan"]["route"] for s in mine if s["plan"]][1:].count("pipelined") >= 1
