"""The collision-avoidance MDP through the same verifier: independent semantics, properties."""

import json
import tempfile
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.support import collision_reference, collision_toml
from twinguard.generator import parse_scenario, write_model
from twinguard.verifier.cli import main
from twinguard.verifier.planning import Checker
from twinguard.verifier.storm import build

GOLDEN = Path(__file__).parents[1] / "generator" / "golden"
PINNED = {"enc_small": (1375, 6836, 2147), "enc_gentle": (63, 138, 81)}
SETTINGS = dict(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.parametrize("name", sorted(PINNED))
def test_golden_encounters_build_to_pinned_sizes(name):
    b = build(GOLDEN / f"{name}.prism")
    assert (b.size["states"], b.size["transitions"], b.size["choices"]) == PINNED[name]


walks = st.sampled_from([(0.25, 0.5, 0.25), (0.0, 1.0, 0.0), (0.1, 0.6, 0.3), (0.5, 0.0, 0.5), (0.0, 0.7, 0.3)])


@st.composite
def encounters(draw, **fixed):
    bands = draw(st.integers(2, 5))
    fl = draw(st.integers(2, 4))
    down, stay, up = fixed.pop("walk", None) or draw(walks)
    kw = dict(
        bands=bands,
        own=draw(st.integers(0, bands - 1)),
        intruder=draw(st.integers(0, bands - 1)),
        horizon=draw(st.integers(1, 4)),
        down=down,
        stay=stay,
        up=up,
        failure_level=fl,
        initial=(draw(st.integers(0, fl - 1)), draw(st.integers(0, fl - 1))),
        failure_cost=draw(st.sampled_from([0, 40, 1000])),
        allow_aggressive=draw(st.booleans()) if bands > 2 else False,
    )
    kw.update(fixed)
    return kw


def _analyse(kw, q, threshold=0.5):
    s = parse_scenario(collision_toml(**kw), "enc.toml")
    prism, _ = write_model(s, Path(tempfile.mkdtemp(prefix="twinguard-enc-")))
    built = build(prism)
    q = {k: v for k, v in q.items() if k in built.parameters}
    return s, built, Checker(built.program).analyse(built.instantiate(q), threshold)


probabilities = st.floats(0.01, 0.6)


@settings(**SETTINGS)
@given(kw=encounters(), qg=probabilities, qa=probabilities)
def test_storm_equals_backward_induction(kw, qg, qa):
    s, _, a = _analyse(kw, {"q_gen": qg, "q_agg": qa})
    ref = collision_reference(s, {"q_gen": qg, "q_agg": qa})
    assert a.max_safety.value == pytest.approx(ref["max_safety"], rel=1e-9, abs=1e-12)
    assert a.min_cost.value == pytest.approx(ref["min_cost"], rel=1e-9, abs=1e-9)
    assert a.certificate.ok, a.certificate.as_dict()


@settings(**SETTINGS)
@given(kw=encounters(), q=st.lists(probabilities, min_size=4, max_size=4))
def test_pmax_does_not_increase_with_q(kw, q):
    g1, g2 = sorted(q[:2])
    a1, a2 = sorted(q[2:])
    base = _analyse(kw, {"q_gen": g1, "q_agg": a1})[2].max_safety
    for worse in ({"q_gen": g2, "q_agg": a1}, {"q_gen": g1, "q_agg": a2}):
        assert _analyse(kw, worse)[2].max_safety.lower <= base.upper + 1e-12


@settings(**SETTINGS)
@given(kw=encounters(walk=(0.0, 1.0, 0.0)))
def test_no_damage_and_a_still_intruder_is_always_escapable(kw):
    # with T >= 1 and at least two bands the ownship can always leave the intruder's band
    _, _, a = _analyse(kw, {"q_gen": 0.0, "q_agg": 0.0}, threshold=1.0)
    assert a.max_safety.value == pytest.approx(1.0, abs=1e-12)
    assert a.safest_scheduler_safety.value == pytest.approx(1.0, abs=1e-12)


@settings(**SETTINGS)
@given(kw=encounters(allow_aggressive=True, bands=5))
def test_forbidding_aggressive_manoeuvres_never_raises_pmax(kw):
    q = {"q_gen": 0.0, "q_agg": 0.0}
    with_agg = _analyse(kw, q)[2].max_safety
    without = _analyse({**kw, "allow_aggressive": False}, q)[2].max_safety
    assert without.lower <= with_agg.upper + 1e-12


def test_verify_cli_writes_the_same_report_schema(tmp_path):
    out = tmp_path / "ca"
    result = CliRunner().invoke(main, ["verify", "collision_avoidance", "--out", str(out)])
    assert result.exit_code in (0, 1, 3), result.output
    uav = tmp_path / "uav"
    scen = tmp_path / "tiny.toml"
    from tests.support import scenario_toml

    scen.write_text(scenario_toml())
    CliRunner().invoke(main, ["verify", str(scen), "--out", str(uav)])
    a = json.loads((out / "report.json").read_text())
    b = json.loads((uav / "report.json").read_text())

    def shape(d):
        return {
            k: shape(v) if isinstance(v, dict) and k not in ("estimates", "actions") else type(v).__name__
            for k, v in d.items()
        }

    assert a["schema"] == b["schema"] == "twinguard.safety-report/1"
    assert shape(a)["results"] == shape(b)["results"] and set(a) == set(b)
    assert a["certificate"]["ok"]
    assert a["scheduler"]["summary"]["initial_valuation"]["t"] == 10
