"""Issue 26, item 2: a tie between two choices certified by tightening the optimum's bounds, never
by widening POLICY_TIE. ``Warm.refined`` runs the policy iteration again from the optimal policy
with the improvement tolerance POLICY_TIE_REFINED; its certified bounds hold Storm's sound values
(random models, random estimates), and on the paper mission they certify the tie at t = 6 that the
iteration's own bounds (1.7e-8 relative wide) could not, and only between the two tied choices."""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from twinguard.generator import load_scenario
from twinguard.generator.scenario import models_dir
from twinguard.testing import parametric_mdps, points
from twinguard.verifier.core.tolerances import POLICY_TIE, POLICY_TIE_REFINED
from twinguard.verifier.monitor import MissionModel

from .test_policy_iteration import SETTINGS, _engine, _overlap, _storm

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "mission_paper_cvar_seed7.jsonl"


@settings(max_examples=25, **SETTINGS)
@given(m=parametric_mdps(max_states=6, max_actions=3), data=st.data())
def test_the_refined_optimum_holds_storms_values(m, data):
    model, engine = _engine(m)
    s = int(engine.built.model.initial_states[0])
    q = data.draw(points(model.parameters))
    sol = engine.solve(q, s)
    storm_cost, storm_safety, _ = _storm(engine, q, s)
    if not sol.certified:
        return
    A = engine.warm.ahead(engine.ahead(s))
    ref = engine.warm.refined(A, q, "cost", sol.policy.rows, POLICY_TIE_REFINED)
    if ref is not None:
        cost = ref.values.cost_at(s)
        assert ref.lower_at(s) <= storm_cost.upper * (1 + 1e-12) + 1e-12, (ref.lower_at(s), storm_cost)
        assert cost.upper >= storm_cost.lower * (1 - 1e-12) - 1e-12, (cost, storm_cost)
        _overlap(sol.optimum, storm_cost, "the solve's optimum vs Storm")
    policy, best = engine.safest(q, s)
    ref = engine.warm.refined(A, q, "unsafe", policy.rows, POLICY_TIE_REFINED)
    if ref is not None:
        upper = min(1.0, math.nextafter(1.0 - ref.lower_at(s), math.inf))
        assert upper >= storm_safety.lower * (1 - 1e-12) - 1e-12, (upper, storm_safety)


def test_the_paper_missions_tie_at_t6_is_certified_and_only_that_one():
    assert POLICY_TIE_REFINED < POLICY_TIE  # tightened, not widened
    with tempfile.TemporaryDirectory() as d:
        mm = MissionModel(load_scenario(models_dir() / "paper_cvar.toml"), Path(d))
        step = next(r for r in map(json.loads, GOLDEN.read_text().splitlines()) if r.get("t") == 6)
        assert step["decision"] == {"action": "gentle_north", "policy": "min_cost"}
        s = mm.built.state_index(step["state"])
        choices = mm.choices(s)
        north = choices["gentle_north"]
        tied = {a: mm.engine.tied(step["estimates"], s, [north, c], "cost") for a, c in choices.items()}
    # the storm planner flew gentle_east here: the same minimum cost to the digit
    assert tied["gentle_east"] and tied["gentle_north"]
    assert not any(v for a, v in tied.items() if a not in ("gentle_east", "gentle_north")), tied
