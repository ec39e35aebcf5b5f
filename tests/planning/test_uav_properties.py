"""Property-based tests over small random UAV-delivery scenarios and random q."""

import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from tests.support import scenario_toml, uav_reference
from twinguard.generator import parse_scenario, write_model
from twinguard.verifier.core.errors import ScenarioError
from twinguard.verifier.planning import Checker
from twinguard.verifier.storm import build

SETTINGS = dict(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def scenarios(draw):
    w = draw(st.integers(2, 4))
    h = draw(st.integers(1, 3))
    cells = [(x, y) for x in range(w) for y in range(h)]
    start = draw(st.sampled_from(cells))
    n_targets = draw(st.integers(1, 2))
    targets = []
    prev = start
    for _ in range(n_targets):
        t = draw(st.sampled_from([c for c in cells if c != prev]))
        targets.append(t)
        prev = t
    free = [c for c in cells if c != start and c not in targets]
    no_fly = draw(st.lists(st.sampled_from(free), max_size=2, unique=True)) if free else []
    fl = draw(st.integers(2, 4))
    initial = (draw(st.integers(0, fl - 1)), draw(st.integers(0, fl - 1)))
    text = scenario_toml(
        name="prop",
        width=w,
        height=h,
        start=start,
        targets=tuple(targets),
        no_fly=tuple(no_fly),
        initial=initial,
        failure_level=fl,
        gentle=draw(st.integers(1, 30)),
        aggressive=draw(st.integers(1, 30)),
        failure_cost=draw(st.sampled_from([0, 50, 500])),
    )
    try:
        return parse_scenario(text, "prop.toml")
    except ScenarioError:
        assume(False)


probabilities = st.floats(0.01, 0.6, allow_nan=False)


def _built(scenario):
    d = Path(tempfile.mkdtemp(prefix="twinguard-test-"))
    prism, _ = write_model(scenario, d)
    return build(prism), prism


def _close(a, b, rel=1e-6):
    return abs(a - b) <= rel * max(1.0, abs(a), abs(b))


@settings(**SETTINGS)
@given(s=scenarios(), qg=probabilities, qa=probabilities)
def test_storm_agrees_with_independent_semantics_and_certificate(s, qg, qa):
    built, _ = _built(s)
    analysis = Checker(built.program).analyse(built.instantiate({"q_gen": qg, "q_agg": qa}), 0.5)
    assert analysis.certificate.ok, analysis.certificate.as_dict()
    ref = uav_reference(s, {"q_gen": qg, "q_agg": qa})
    assert _close(analysis.max_safety.value, ref["max_safety"]), (analysis.max_safety, ref)
    assert _close(analysis.min_cost.value, ref["min_cost"]), (analysis.min_cost, ref)
    # the sound bounds enclose the independent value
    assert analysis.max_safety.lower - 1e-9 <= ref["max_safety"] <= analysis.max_safety.upper + 1e-9
    # the min-cost scheduler is no safer than the safest one, and no cheaper than the optimum
    assert analysis.scheduler_safety.value <= analysis.max_safety.upper + 1e-9
    assert analysis.scheduler_cost.value >= analysis.min_cost.lower - 1e-6


@settings(**SETTINGS)
@given(s=scenarios(), q=st.lists(probabilities, min_size=4, max_size=4))
def test_pmax_does_not_increase_with_q(s, q):
    built, _ = _built(s)
    checker = Checker(built.program)
    g1, g2 = sorted(q[:2])
    a1, a2 = sorted(q[2:])
    low = checker.analyse(built.instantiate({"q_gen": g1, "q_agg": a1}), 0.5).max_safety
    more_gen = checker.analyse(built.instantiate({"q_gen": g2, "q_agg": a1}), 0.5).max_safety
    more_agg = checker.analyse(built.instantiate({"q_gen": g1, "q_agg": a2}), 0.5).max_safety
    assert more_gen.lower <= low.upper + 1e-9
    assert more_agg.lower <= low.upper + 1e-9


@settings(**SETTINGS)
@given(s=scenarios(), qg=probabilities, qa=probabilities)
def test_instantiation_equals_building_with_constants(s, qg, qa):
    built, prism = _built(s)
    plain = build(prism, {"q_gen": repr(qg), "q_agg": repr(qa)})
    assert not plain.is_parametric
    inst = built.instantiate({"q_gen": qg, "q_agg": qa})
    assert (inst.nr_states, inst.nr_transitions, inst.nr_choices) == (
        plain.model.nr_states,
        plain.model.nr_transitions,
        plain.model.nr_choices,
    )
    a = Checker(built.program).analyse(inst, 0.5)
    b = Checker(plain.program).analyse(plain.model, 0.5)
    # (the min-cost scheduler itself need not be unique: with ties its safety may differ)
    for key in ("max_safety", "min_cost", "scheduler_cost"):
        assert _close(getattr(a, key).value, getattr(b, key).value, 1e-9), key


def test_zero_damage_makes_the_mission_safe():
    s = parse_scenario(scenario_toml(width=4, height=3, targets=((3, 2), (0, 2))), "z.toml")
    built, _ = _built(s)
    a = Checker(built.program).analyse(built.instantiate({"q_gen": 0.0, "q_agg": 0.0}), 1.0)
    assert a.max_safety.value == pytest.approx(1.0)
    assert a.verdict == "holds"
    # all aggressive, no failures: cost = shortest path length x aggressive cost
    assert a.min_cost.value == pytest.approx(s.spec["shortest_mission"] * 10)
