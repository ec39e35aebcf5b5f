"""The robust value iteration on the states ahead of the current state only
(twinguard.verifier.planning._robust_levels, Structure.restricted): on random small parametric MDPs,
random states and random boxes, the restricted iteration's bounds at every state ahead overlap the
whole model's (both are sound, so they must), the plans it picks are certified on their chains with
bounds that hold against Storm's values at every corner of the box, and where the two routes pick
different rows at the current state both choices are tied within the certified bounds. A set of
states that is not closed under successors is refused."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.planning.test_robust_chain import PARAMS, _planner, _storm, models
from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.planning._robust_box import Box
from twinguard.verifier.planning.engine import Engine


@st.composite
def boxes(draw):
    out = {}
    for p in PARAMS:
        lo = draw(st.floats(0.02, 0.6))
        out[p] = (lo, min(0.95, lo + draw(st.floats(0.0, 0.3))))
    return Box(out)


def _overlap(a: Bounds, b: Bounds, slack: float = 0.0) -> bool:
    return a.lower <= b.upper + slack and b.lower <= a.upper + slack


@settings(max_examples=15, deadline=None, suppress_health_check=list(HealthCheck))
@given(model=models(), box=boxes(), pick=st.integers(0, 2**16), mode=st.sampled_from(["penalty", "safety"]))
def test_the_iteration_on_the_states_ahead_agrees_with_the_whole_model_and_holds_at_the_corners(
    tmp_path_factory, model, box, pick, mode
):
    n, actions = model
    planner = _planner(tmp_path_factory.mktemp("ra"), n, actions)
    am = planner.am
    live = np.flatnonzero(~am.done)
    s = int(live[pick % len(live)])
    ahead = Engine(planner.built, planner.checker, stopping=True).ahead(s)
    assert ahead is not None and ahead[s]
    # the arrays on the states ahead against the whole model's: every bound at every state ahead
    whole, part = planner.arrays(box), planner.arrays(box, ahead)
    for objective in ("safety", "cost"):
        w, r = whole.solve(objective, precision=1e-6), part.solve(objective, precision=1e-6)
        for t in np.flatnonzero(ahead):
            assert _overlap(w.at(int(t)), r.at(int(t))), (objective, t, w.at(int(t)), r.at(int(t)))
        assert r.rows is not None and w.rows is not None
        # the rows outside the states ahead are each state's first (nothing was computed there)
        outside = np.flatnonzero(~ahead)
        assert np.array_equal(r.rows[outside], am.groups[outside])
    # the plans from s on both routes, certified on their chains
    mine = planner.plan(box, mode=mode, state=s, on_chain=True, ahead=ahead)
    theirs = planner.plan(box, mode=mode, state=s, on_chain=True)
    assert mine.proof is not None and mine.proof.proven
    cert = planner.certify_step(mine)
    assert cert["certificate"] == "inductive" and cert["proven"]
    assert _overlap(mine.max_safety, theirs.max_safety)
    if mine.rows[s] == theirs.rows[s]:
        assert _overlap(mine.safety, theirs.safety) and _overlap(mine.cost, theirs.cost)
    else:  # a tie: the other route's choice is as good within the certified bounds
        key = (mine.cost, theirs.cost) if mode == "penalty" else (mine.safety, theirs.safety)
        assert _overlap(*key, slack=1e-6 * max(1.0, abs(key[0].upper)))
    ws, wc = Bounds.of_dict(cert["worst_case_safety"]), Bounds.of_dict(cert["worst_case_cost"])
    at_corners = [_storm(planner, mine.rows, q, s) for q in box.corners()]
    for safety, cost in at_corners:  # proven for every q of the box
        assert ws.lower <= safety.upper and wc.upper >= cost.lower
    # the worst case is attained at a corner (the entries are affine in each parameter): the
    # certified bounds contain the least safety and the greatest cost Storm finds there
    assert min(x.lower for x, _ in at_corners) <= ws.upper
    assert max(c.upper for _, c in at_corners) >= wc.lower


def test_a_set_of_states_not_closed_under_successors_is_refused(tmp_path):
    # 0 -> 1 -> goal: {0} alone misses its successor 1
    planner = _planner(tmp_path, 2, [[(0, {1: 1}, 1)], [(1, {2: 1}, 1)]])
    am = planner.am
    s0 = int(np.flatnonzero(~am.done)[0])
    ahead = Engine(planner.built, planner.checker, stopping=True).ahead(s0)
    assert ahead is not None and ahead.sum() == 2
    broken = ahead.copy()
    broken[[t for t in np.flatnonzero(ahead) if t != s0]] = False  # s0 without its successor
    with pytest.raises(ValueError, match="not closed under successors"):
        planner.structure.restricted(broken)
    # the whole set of non-done states is the whole structure itself
    assert planner.structure.restricted(~am.done) is planner.structure
    # from state 1 the states ahead are a strict subset: the restricted plan is the whole model's
    s1 = int([t for t in np.flatnonzero(ahead) if t != s0][0])
    ahead1 = Engine(planner.built, planner.checker, stopping=True).ahead(s1)
    assert ahead1 is not None and ahead1.sum() == 1
    box = Box({"qa": (0.1, 0.2), "qb": (0.3, 0.4)})
    mine = planner.plan(box, state=s1, on_chain=True, ahead=ahead1)
    theirs = planner.plan(box, state=s1, on_chain=True)
    assert planner.structure_of(ahead1) is not planner.structure
    assert mine.rows[s1] == theirs.rows[s1] and mine.safety == theirs.safety and mine.cost == theirs.cost
    assert _overlap(mine.max_safety, theirs.max_safety)
