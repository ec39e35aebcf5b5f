"""Issue 26, item 2: a mission's first safest solve starts from the min-cost policy by default
(``engine.WARM_SAFEST``), no longer from Storm's values. The golden paper mission (seed 7) was
regenerated for it (tests/golden/mission_paper_cvar_seed7.jsonl, records t = 5 and t = 6 only), and
this test states why that change is sound: flown both ways, the mission decides the same manoeuvre
at every step; at t = 5, the one step that flies the safest policy, both safest policies have the
same certified safety (the best achievable, to the digit), and the warm one is the cheaper of the
two (its cost's upper bound below the other's lower bound), so its logged gap falls within ``gap``
and t = 6 flies the previous estimate's min-cost policy on the fast path, the same manoeuvre, with
its certified gap to that step's optimum."""

from __future__ import annotations

import json
import math
from pathlib import Path

from twinguard.generator import load_scenario
from twinguard.generator.scenario import models_dir
from twinguard.verifier.monitor import Mission, MissionModel, MonitorOptions
from twinguard.verifier.planning import engine as engine_module


def _fly(mm: MissionModel, folder: Path, name: str, warm_safest: bool) -> list[dict]:
    mm.engine.set_warm(engine_module.REUSE_ORDER, warm_safest)
    settings = MonitorOptions(seed=7).resolve(mm.scenario, mm.parameters)
    path = folder / f"{name}.jsonl"
    Mission(mm, settings, path).run()
    return [r for r in map(json.loads, path.read_text().splitlines()) if r["kind"] == "step"]


def test_the_warm_first_safest_solve_decides_as_storms_start_with_the_same_safety(tmp_path):
    assert engine_module.WARM_SAFEST  # the default this test explains
    mm = MissionModel(load_scenario(models_dir() / "paper_cvar.toml"), tmp_path / "model")
    warm = _fly(mm, tmp_path, "warm", True)
    cold = _fly(mm, tmp_path, "cold", False)
    assert [(r["t"], r["state"], r["decision"]) for r in warm] == [(r["t"], r["state"], r["decision"]) for r in cold]
    safest = [i for i, r in enumerate(cold) if r["decision"] and r["decision"]["policy"] == "max_safety"]
    assert safest, "the paper mission flies the safest policy at some step"
    for i in safest:
        w, c = warm[i]["plan"], cold[i]["plan"]
        for k in ("lower", "upper"):
            assert math.isclose(w["safety"][k], c["safety"][k], rel_tol=1e-12), (warm[i]["t"], k)
            assert math.isclose(w["max_safety"][k], c["max_safety"][k], rel_tol=1e-12), (warm[i]["t"], k)
        assert w["expected_cost_to_go"]["upper"] < c["expected_cost_to_go"]["lower"]  # strictly cheaper
        assert w["gap"] < c["gap"]
    first, nxt = safest[0], safest[0] + 1
    allowed = MonitorOptions(seed=7).resolve(mm.scenario, mm.parameters).gap
    assert warm[first]["plan"]["gap"] <= allowed < cold[first]["plan"]["gap"]  # the fast path's condition
    assert warm[nxt]["plan"]["route"] == "pipelined" and cold[nxt]["plan"]["route"] == "full"
    assert warm[nxt]["plan"]["gap"] <= allowed
    # every step but the safest one and the next is the same record, digits included
    differ = {i for i, (w, c) in enumerate(zip(warm, cold)) if (w["plan"], w["alert"]) != (c["plan"], c["alert"])}
    assert differ <= {first, nxt}, sorted(warm[i]["t"] for i in differ)
