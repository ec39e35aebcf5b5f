"""The strategies of twinguard.testing draw what they promise, checked independently: every MDP
builds in Storm and every row of it is a distribution at every admissible parameter value, every
scenario validates and builds, boxes lie strictly inside (0, 1) and read back as --region text."""

from fractions import Fraction

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twinguard.generator import parse_scenario
from twinguard.testing import (
    boxes,
    parametric_mdps,
    points,
    posteriors,
    reference_model,
    regions,
    scenario_texts,
    schedulers,
)
from twinguard.verifier import storm
from twinguard.verifier.core import risk
from twinguard.verifier.planning import Checker, parse_box

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _rows_are_distributions(model, q):
    """Every choice of the MDP at q: probabilities in [0, 1] summing to one (within rounding)."""
    mdp = model.built.instantiate(q) if model.parameters else model.built.model
    a = storm.export_arrays(mdp)
    sums = np.asarray(a.matrix.sum(axis=1)).ravel()
    assert np.all(np.abs(sums - 1.0) <= 1e-12), (q, sums)
    assert a.matrix.data.min() >= 0.0 and a.matrix.data.max() <= 1.0
    return mdp


@settings(max_examples=25, **SETTINGS)
@given(m=parametric_mdps(), data=st.data())
def test_every_drawn_mdp_builds_and_is_a_distribution_wherever_admissible(m, data):
    # the rows are distributions for every p, exactly: as data (low and high are distributions) ...
    for cs in m.choices:
        for c in cs:
            for d in (c.low, c.high):
                assert sum((p for _, p in d), Fraction(0)) == 1 and all(p > 0 for _, p in d)
            assert any(t > m.choices.index(cs) for t, _ in c.low) and any(t > m.choices.index(cs) for t, _ in c.high)
    # ... and as Storm builds them (its parametric build checks the sums symbolically)
    model = reference_model(m)
    assert model.parameters == m.parameters and m.parameters and set(m.admissible) == set(m.parameters)
    assert model.built.size["states"] == m.states + 2
    ends = data.draw(st.sampled_from([0.0, 1.0]))
    for q in (data.draw(points(m.parameters)), {p: ends for p in m.parameters}):
        mdp = _rows_are_distributions(model, q)
        a = storm.export_arrays(mdp, rewards=("cost",), labels=("goal", "crash", "done"))
        assert a.labels["goal"].sum() == 1 and a.labels["crash"].sum() == 1 and a.labels["done"].sum() == 2
    # stopping: every scheduler ends in goal or crash almost surely (Storm's graph analysis)
    assert Checker(model.built.program).stops(model.built.instantiate(data.draw(points(m.parameters))))


@settings(max_examples=15, **SETTINGS)
@given(m=parametric_mdps(stopping=False, parameters=("r",)))
def test_mdps_that_need_not_stop_build_too(m):
    model = reference_model(m)
    assert model.parameters == ["r"]
    _rows_are_distributions(model, {"r": 0.5})


@settings(max_examples=6, **SETTINGS)
@given(text=scenario_texts())
def test_every_drawn_scenario_validates_and_builds(text):
    s = parse_scenario(text, "drawn.toml")  # raises on an invalid one
    assert s.model == "uav_delivery" and s.estimated_states <= 4 * 3 * 3 * 16 * 3
    model = reference_model(s)
    assert model.parameters == ["q_gen", "q_agg"]
    _rows_are_distributions(model, {"q_gen": 0.3, "q_agg": 0.6})


@settings(max_examples=50, **SETTINGS)
@given(box=boxes(["a", "b"]), text=regions(["a", "b"], max_width=0.5), q=points(["a", "b"]))
def test_boxes_lie_strictly_inside_the_unit_interval_and_read_back(box, text, q):
    for lo, hi in box.parameters.values():
        assert 0.0 < lo <= hi < 1.0 and hi - lo <= 0.2 + 1e-12
    assert parse_box(box.region_text(), ["a", "b"]) == box  # the --region syntax, exactly
    assert all(0.0 < lo <= hi < 1.0 for lo, hi in parse_box(text, ["a", "b"]).parameters.values())
    assert all(0.0 < v < 1.0 for v in q.values())


@settings(max_examples=30, **SETTINGS)
@given(box=boxes(["a"]), data=st.data())
def test_points_within_a_box_lie_in_it(box, data):
    assert box.contains(data.draw(points(box)))


@settings(max_examples=50, **SETTINGS)
@given(d=posteriors(), e=posteriors(integral=False))
def test_posteriors_are_betas_with_their_risk_measures(d, e):
    for b in (d, e):
        assert isinstance(b, risk.Beta) and b.a > 0 and b.b > 0
        assert 0.0 <= risk.mean(b) <= risk.cvar(b, 0.25) <= 1.0
    assert float(d.a).is_integer() and float(d.b).is_integer()


@settings(max_examples=15, **SETTINGS)
@given(m=parametric_mdps(), data=st.data())
def test_drawn_schedulers_decide_every_decision_with_an_offered_action(m, data):
    model = reference_model(m)
    for randomised in (False, True):
        sched = data.draw(schedulers(model, randomised=randomised))
        assert set(sched) == set(model.decisions())
        for key, act in sched.items():
            dist = {act: 1.0} if isinstance(act, str) else act
            assert set(dist) <= set(model.decisions()[key]) and abs(sum(dist.values()) - 1.0) < 1e-12
