"""The reference evaluation agrees with Storm within the bounds (property-based, on random MDPs,
random schedulers and random points), its two solvers agree with each other, schedulers given as a
file, a mapping or a function mean the same, and a scheduler that does not cover a state it reaches
is refused with a message naming the state."""

import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.testing.helpers import detour, storm_scheduler
from twinguard.testing import (
    assert_bounds_contain,
    assert_storm_agrees,
    parametric_mdps,
    points,
    reference_evaluation,
    reference_model,
    scenarios,
    schedulers,
)
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.planning import Checker

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])
Q = {"q_gen": 0.2, "q_agg": 0.35}


@settings(max_examples=25, **SETTINGS)
@given(m=parametric_mdps(), data=st.data())
def test_the_reference_agrees_with_storm_on_random_models_and_schedulers(m, data):
    model = reference_model(m)
    sched = data.draw(schedulers(model, randomised=data.draw(st.booleans())))
    q = data.draw(points(model.parameters))
    agreed = assert_storm_agrees(model, sched, params=q)
    r = agreed.reference
    assert r.method == "exact" and r.safety_exact is not None and r.cost_exact is not None
    assert 0 <= r.safety.lower <= r.safety.upper <= 1 and r.cost.value < math.inf  # stopping: finite
    # the float solver's rigorous bounds contain the exact value
    f = reference_evaluation(model, sched, q, method="float")
    assert_bounds_contain(f.safety, r.safety_exact, what="float vs exact safety")
    assert_bounds_contain(f.cost, r.cost_exact, what="float vs exact cost")


@settings(max_examples=20, **SETTINGS)
@given(m=parametric_mdps(stopping=False), data=st.data())
def test_the_reference_agrees_with_storm_where_a_scheduler_may_never_stop(m, data):
    model = reference_model(m)
    sched = data.draw(schedulers(model))
    agreed = assert_storm_agrees(model, sched, params=data.draw(points(model.parameters)))
    # an infinite expected cost (the scheduler loops for ever with positive probability) on both sides
    assert (agreed.reference.cost.value == math.inf) == (agreed.storm_cost.value == math.inf)


@settings(max_examples=5, **SETTINGS)
@given(s=scenarios(), data=st.data())
def test_the_reference_agrees_with_storm_on_drawn_scenarios(tmp_path_factory, s, data):
    model = reference_model(s)
    q = data.draw(points(model.parameters, edge=0.01))
    folder = tmp_path_factory.mktemp("drawn")
    analysis = Checker(model.built.program).analyse(model.built.instantiate(q), 0.5)
    r = assert_storm_agrees(model, storm_scheduler(model, q, folder), params=q).reference
    assert_bounds_contain(analysis.scheduler_safety, r.safety, what="Storm's min-cost scheduler safety")
    assert_bounds_contain(analysis.scheduler_cost, r.cost, what="Storm's min-cost scheduler cost")


def test_storms_own_schedulers_evaluate_to_what_storm_reported(tmp_path):
    model = detour()
    analysis = Checker(model.built.program).analyse(model.built.instantiate(Q), 0.5)
    for objective, safety in (
        ("min_cost", analysis.scheduler_safety),
        ("max_safety", analysis.safest_scheduler_safety),
    ):
        r = reference_evaluation(model, storm_scheduler(model, Q, tmp_path, objective), Q)
        assert_bounds_contain(safety, r.safety, what=objective)
        assert r.method == "exact" and r.chain_states > 10
    cost = reference_evaluation(model, tmp_path / "scheduler_min_cost.json", Q).cost
    assert_bounds_contain(analysis.scheduler_cost, cost, what="min-cost scheduler's cost")
    assert_bounds_contain(analysis.min_cost, cost, what="the optimum")


def test_a_file_a_mapping_and_a_function_are_the_same_scheduler(tmp_path):
    model = detour()
    path = storm_scheduler(model, Q, tmp_path)
    doc = json.loads(path.read_text())
    names = doc["variables"][:-1]
    rows = {tuple(r[:-1]): r[-1] for r in doc["states"]}
    order = [names.index(v) for v in model.variables]
    mapping = {tuple(k[i] for i in order): a for k, a in rows.items()}

    def function(state):
        return rows.get(tuple(state[v] for v in names))

    values = [reference_evaluation(model, s, Q) for s in (path, mapping, function)]
    assert len({(v.safety_exact, v.cost_exact) for v in values}) == 1
    assert [v.scheduler for v in values] == [str(path), "the scheduler mapping", "the scheduler function"]


def test_a_randomised_scheduler_mixes_exactly(tmp_path):
    model = detour()
    start = model.show(tuple(model.at(Q).table[model.at(Q).initial]))
    assert start == "(x=0, y=0, k=0, z1=0, z2=0, pending=0)"
    doc = json.loads(storm_scheduler(model, Q, tmp_path).read_text())  # a route that never comes back
    assert doc["variables"][:-1] == model.variables
    base = {tuple(r[:-1]): r[-1] for r in doc["states"]}
    key = (0, 0, 0, 0, 0, 0)
    one = {**base, key: "gentle_north"}
    other = {**base, key: "aggressive_north"}
    mixed = {**base, key: {"gentle_north": 0.25, "aggressive_north": 0.75}}
    a, b, c = (reference_evaluation(model, s, Q) for s in (one, other, mixed))
    # a mix at the start alone is the mix of the two values (the route never returns to it)
    assert c.safety_exact == a.safety_exact / 4 + 3 * b.safety_exact / 4
    assert c.cost_exact == a.cost_exact / 4 + 3 * b.cost_exact / 4


def test_a_scheduler_that_misses_a_state_it_reaches_is_refused_naming_it(tmp_path):
    model = detour()
    path = storm_scheduler(model, Q, tmp_path)
    doc = json.loads(path.read_text())
    first = doc["states"][doc["initial_state"]]
    assert first[-1] == "aggressive_north"  # the cheap way round the no-fly cell
    # drop the state the first manoeuvre leads to when it does no damage
    kept = [r for r in doc["states"] if r[:-1] != [0, 1, 0, 0, 0, 0]]  # x, y, k, z1, z2, pending
    assert len(kept) == len(doc["states"]) - 1
    doc["states"], doc["initial_state"] = kept, kept.index(first)
    path.write_text(json.dumps(doc))
    with pytest.raises(UsageError) as e:
        reference_evaluation(model, path, Q)
    msg = str(e.value)
    assert f"{path} does not cover the state (x=0, y=1, k=0, z1=0, z2=0, pending=0)" in msg
    assert "which its policy reaches at q_gen=0.2, q_agg=0.35" in msg
    assert "reached by wear from (x=0, y=1, k=0, z1=0, z2=0, pending=2); aggressive_north from (x=0, y=0" in msg
    assert msg.endswith(
        "give it an action there (the model offers gentle_south, gentle_east, aggressive_south, aggressive_east)"
    )


def test_bad_input_is_an_error_naming_it():
    model = detour()
    with pytest.raises(
        UsageError, match="does not cover the state .x=0, y=0, k=0, z1=0, z2=0, pending=0., where its evaluation starts"
    ):
        reference_evaluation(model, {}, Q)
    with pytest.raises(
        UsageError,
        match="takes action 'fly' in state .x=0, y=0.*does not offer there .actions there: gentle_north, gentle_east",
    ):
        reference_evaluation(model, lambda s: "fly", Q)
    with pytest.raises(UsageError, match="no value for parameter.s. q_agg"):
        reference_evaluation(model, lambda s: "gentle_north", {"q_gen": 0.1})
    with pytest.raises(UsageError, match="the probabilities sum to 0.5, not 1"):
        reference_evaluation(model, lambda s: {"gentle_north": 0.5}, Q)
    with pytest.raises(UsageError, match="from_state: w is not a variable"):
        reference_evaluation(model, lambda s: "gentle_north", Q, from_state={"w": 1})
