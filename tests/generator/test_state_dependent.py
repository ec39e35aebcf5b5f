"""State-dependent damage (issue 17): the scenario forms (bands, growth), their validation, the
rendered model (plain PRISM, multilinear) and Storm against the independent reference solver."""

import re
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from tests.support import collision_reference, collision_toml, scenario_toml, uav_reference
from twinguard.generator import parse_scenario, render_model, write_model
from twinguard.verifier import storm
from twinguard.verifier.core.errors import ModelError, ScenarioError
from twinguard.verifier.planning import Checker
from twinguard.verifier.planning.affine import AffineModel


def with_law(text: str, name: str, body: str) -> str:
    """Replace the [parameters.NAME] table of a scenario text by ``body``."""
    pattern = re.compile(rf"\[parameters\.{name}\]\n(?:[^\[\n][^\n]*\n?)*")
    assert pattern.search(text), name
    return pattern.sub(f"[parameters.{name}]\n{body}\n\n", text, count=1)


def banded(fl=4, gen="bands = [[0, 1], [2, 3]]\nprior = { alpha = 2, beta = 20 }", agg=None, **kw):
    text = with_law(scenario_toml(failure_level=fl, **kw), "q_gen", gen)
    return with_law(text, "q_agg", agg) if agg else text


def _error(text):
    with pytest.raises(ScenarioError) as e:
        parse_scenario(text, "sd.toml")
    return e.value


# -- validation ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "body, field, words",
    [
        (
            "bands = [[0, 1], [1, 3]]\nprior = { alpha = 2, beta = 20 }",
            "parameters.q_gen.bands",
            "level 1 is in band 0 and in band 1",
        ),
        (
            "bands = [[0, 1], [3, 3]]\nprior = { alpha = 2, beta = 20 }",
            "parameters.q_gen.bands",
            "level 2 is in no band",
        ),
        ("bands = [[2, 3], [0, 1]]\nprior = { alpha = 2, beta = 20 }", "parameters.q_gen.bands", "comes before band 0"),
        (
            "bands = [[0, 1], [2, 4]]\nprior = { alpha = 2, beta = 20 }",
            "parameters.q_gen.bands",
            "leaves the levels 0..3",
        ),
        (
            "bands = [[0, 3]]\nprior = { alpha = 2, beta = 20 }",
            "parameters.q_gen.bands",
            "one band is the state-invariant",
        ),
        (
            "bands = [[0, 1], [2, 3]]\nprior = [{ alpha = 2, beta = 20 }]",
            "parameters.q_gen.prior",
            "1 value(s) for 2 band(s)",
        ),
        (
            "bands = [[0, 1], [2, 3]]\nprior = [{ alpha = 2, beta = 20 }, { alpha = -1, beta = 3 }]",
            "parameters.q_gen.prior",
            "band 1: alpha must be > 0",
        ),
        (
            "bands = [[0, 1], [2, 3]]\nprior = { alpha = 2, beta = 20 }\ntrue = [0.1, 0.2, 0.3]",
            "parameters.q_gen.true",
            "3 value(s) for 2 band(s)",
        ),
        (
            "bands = [[0, 1], [2, 3]]\nprior = { alpha = 2, beta = 20 }\ntrue = [0.1, 1.5]",
            "parameters.q_gen.true",
            "band 1: must be < 1.0",
        ),
        (
            "prior = { alpha = 2, beta = 20 }\ngrowth = [1, 1, 0, 2]",
            "parameters.q_gen.growth",
            "level 2: must be > 0.0",
        ),
        (
            "prior = { alpha = 2, beta = 20 }\ngrowth = [1, 1, 2]",
            "parameters.q_gen.growth",
            "one factor per level 0..3",
        ),
        (
            "prior = { alpha = 2, beta = 20 }\ngrowth = [1, 1, 2, 4]\ncap = 0.8\ntrue = 0.3",
            "parameters.q_gen.true",
            "above the cap 0.8",
        ),
        ("prior = { alpha = 2, beta = 20 }\ncap = 0.5", "parameters.q_gen.cap", "needs growth"),
        (
            "bands = [[0, 1], [2, 3]]\ngrowth = [1, 1, 1, 1]\nprior = { alpha = 2, beta = 20 }",
            "parameters.q_gen.bands",
            "bands or growth, not both",
        ),
        ("prior = [{ alpha = 2, beta = 20 }, { alpha = 2, beta = 20 }]", "parameters.q_gen.prior", "needs bands"),
    ],
)
def test_bad_laws_name_file_line_and_field(body, field, words):
    text = banded(gen=body)
    e = _error(text)
    assert e.field == field and words in e.message, (e.field, e.message)
    key = field.rsplit(".", 1)[1]
    assert text.splitlines()[e.line - 1].startswith(f"{key} ="), (e.line, text.splitlines()[e.line - 1])
    assert e.file == "sd.toml"


def test_a_band_parameter_cannot_shadow_a_declared_one():
    text = banded() + "\n[parameters.q_gen_b1]\nprior = { alpha = 2, beta = 3 }\n"
    e = _error(text)
    assert e.field == "parameters.q_gen_b1" and "band 1 of q_gen" in e.message


def test_bands_expand_into_one_parameter_per_band_with_its_prior_and_truth():
    s = parse_scenario(
        banded(gen="bands = [[0, 0], [1, 3]]\nprior = [{ alpha = 2, beta = 20 }, { mode = 0.1 }]\ntrue = [0.02, 0.2]"),
        "sd.toml",
    )
    assert list(s.parameters) == ["q_gen_b0", "q_gen_b1", "q_agg"]
    assert (s.parameters["q_gen_b0"].prior.beta, s.parameters["q_gen_b1"].prior.beta) == (20.0, 10.0)
    assert s.true_values() == {"q_gen_b0": 0.02, "q_gen_b1": 0.2}
    assert s.law("q_gen").parameters == ("q_gen_b0", "q_gen_b1", "q_gen_b1", "q_gen_b1")
    assert not s.law("q_agg").state_dependent and s.law("q_gen").state_dependent
    assert s.report_context()["damage_laws"]["q_gen"]["bands"] == {"q_gen_b0": [0, 0], "q_gen_b1": [1, 3]}


# -- the rendered model ------------------------------------------------------------------------------
def test_all_growth_factors_one_render_the_state_invariant_model_byte_for_byte():
    plain = render_model(parse_scenario(scenario_toml(failure_level=4), "sd.toml"))
    flat = render_model(
        parse_scenario(banded(gen="prior = { alpha = 2, beta = 20 }\ngrowth = [1, 1, 1, 1]"), "sd.toml")
    )
    assert flat == plain


def test_state_dependent_model_is_plain_prism_and_affine_in_one_parameter_per_entry():
    s = parse_scenario(banded(agg="prior = { alpha = 2, beta = 8 }\ngrowth = [1, 1.5, 2, 2.5]\ncap = 0.9"), "sd.toml")
    text = render_model(s)
    assert "const double q_gen_b0;\nconst double q_gen_b1;\nconst double q_agg;" in text
    assert "min(" not in text and "max(" not in text
    assert "[wear] pending=1 & !crash & z2>=2 -> q_gen_b1:" in text
    assert "[wear] pending=2 & !crash & z2=3 -> 2.5*q_agg:" in text
    built = _built(s)
    assert built.is_parametric and sorted(built.parameters) == ["q_agg", "q_gen_b0", "q_gen_b1"]
    # the engine's affine form (it refuses an entry depending on two parameters) holds the model
    # exactly: at a point inside the cap it equals Storm's instantiation
    affine = AffineModel.of(built)
    q = {"q_gen_b0": 0.05, "q_gen_b1": 0.2, "q_agg": 0.3}
    exported = storm.export_arrays(built.instantiate(q, keep_structure=True))
    assert abs(affine.matrix(q) - exported.matrix).max() < 1e-12


def test_a_band_below_the_initial_damage_is_not_declared():
    s = parse_scenario(banded(initial=(2, 3)), "sd.toml")
    text = render_model(s)
    assert "q_gen_b0" not in text and "const double q_gen_b1;" in text
    assert "[wear] pending=1 & !crash & z2>=2 -> q_gen_b1:" in text
    _built(s)  # Storm would refuse a declared parameter no transition depends on


def _built(scenario):
    d = Path(tempfile.mkdtemp(prefix="twinguard-sd-"))
    prism, _ = write_model(scenario, d)
    return storm.build(prism, stochastic_by_construction=True)


def _close(a, b, rel=1e-6):
    return abs(a - b) <= rel * max(1.0, abs(a), abs(b))


# -- Storm against the reference solver ---------------------------------------------------------------
@st.composite
def uav_scenarios(draw):
    w, h = draw(st.integers(2, 3)), draw(st.integers(1, 3))
    cells = [(x, y) for x in range(w) for y in range(h)]
    start = draw(st.sampled_from(cells))
    target = draw(st.sampled_from([c for c in cells if c != start]))
    fl = draw(st.integers(2, 4))
    cut = draw(st.integers(0, fl - 2))  # bands [0..cut], [cut+1..fl-1]
    q_lo, q_hi = draw(st.floats(0.01, 0.4)), draw(st.floats(0.01, 0.4))
    growth = [draw(st.sampled_from([0.5, 1.0, 1.5, 2.0])) for _ in range(fl)]
    scale = draw(st.floats(0.01, 0.45))
    text = scenario_toml(
        name="sdprop",
        width=w,
        height=h,
        start=start,
        targets=(target,),
        failure_level=fl,
        initial=(draw(st.integers(0, fl - 1)), draw(st.integers(0, fl - 1))),
        gentle=draw(st.integers(1, 30)),
        aggressive=draw(st.integers(1, 30)),
        failure_cost=draw(st.sampled_from([0, 50, 500])),
    )
    text = with_law(text, "q_gen", f"bands = [[0, {cut}], [{cut + 1}, {fl - 1}]]\nprior = {{ alpha = 2, beta = 20 }}")
    text = with_law(text, "q_agg", f"prior = {{ alpha = 2, beta = 8 }}\ngrowth = {growth}")
    try:
        s = parse_scenario(text, "sdprop.toml")
    except ScenarioError:
        assume(False)

    # the reference's semantics, from the drawn values alone: q of a panel at level z
    def rate(cls, z):
        return (q_lo if z <= cut else q_hi) if cls == "q_gen" else growth[z] * scale

    return s, {"q_gen_b0": q_lo, "q_gen_b1": q_hi, "q_agg": scale}, rate


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=uav_scenarios())
def test_storm_agrees_with_the_reference_on_state_dependent_uav_missions(case):
    s, values, rate = case
    try:
        built = _built(s)
    except ModelError as e:  # a mission too short to reach a band: Storm refuses the unused parameter
        assume("no transition depends on it" not in e.message)
        raise
    mdp = built.instantiate({k: v for k, v in values.items() if k in built.parameters}, valuations=True)
    analysis = Checker(built.program).analyse(mdp, 0.5)
    assert analysis.certificate.ok, analysis.certificate.as_dict()
    policy = _policy(built, mdp, analysis.scheduler)
    ref = uav_reference(s, rate, policy=policy)
    assert _close(analysis.max_safety.value, ref["max_safety"]), (analysis.max_safety, ref)
    assert _close(analysis.min_cost.value, ref["min_cost"]), (analysis.min_cost, ref)
    # the scheduler twinguard returns, evaluated by the reference, has the safety twinguard reports
    assert _close(analysis.scheduler_safety.value, ref["policy_safety"]), (analysis.scheduler_safety, ref)
    assert _close(analysis.scheduler_cost.value, ref["policy_cost"]), (analysis.scheduler_cost, ref)


def _policy(built, mdp, scheduler):
    ex = storm.export_arrays(mdp)
    chosen = ex.groups[:-1] + storm.scheduler_choices(scheduler, ex.n_states)
    acts = {}
    for st_, c in enumerate(chosen):
        v = built.valuation_of(st_)
        if v["pending"] == 0:
            acts[(v["x"], v["y"], v["k"], v["z1"], v["z2"])] = ex.action_of(int(c))
    return lambda x, y, k, z1, z2: acts.get((x, y, k, z1, z2))


@pytest.mark.parametrize("fl, cut, values", [(3, 0, (0.05, 0.3)), (4, 2, (0.2, 0.02))])
def test_storm_agrees_with_the_reference_on_banded_encounters(fl, cut, values):
    text = collision_toml(failure_level=fl, initial=(0, 1), horizon=3)
    text = with_law(text, "q_gen", f"bands = [[0, {cut}], [{cut + 1}, {fl - 1}]]\nprior = {{ alpha = 2, beta = 20 }}")
    text = with_law(text, "q_agg", f"prior = {{ alpha = 2, beta = 8 }}\ngrowth = {[1.0 + z for z in range(fl)]}")
    s = parse_scenario(text, "enc.toml")
    q = {"q_gen_b0": values[0], "q_gen_b1": values[1], "q_agg": 0.1}
    built = _built(s)
    analysis = Checker(built.program).analyse(built.instantiate(q), 0.5)
    rate = lambda cls, z: (values[0] if z <= cut else values[1]) if cls == "q_gen" else (1.0 + z) * 0.1
    ref = collision_reference(s, rate)
    assert _close(analysis.max_safety.value, ref["max_safety"]) and _close(analysis.min_cost.value, ref["min_cost"])


def test_equal_band_values_give_the_state_invariant_results_exactly():
    plain = parse_scenario(
        scenario_toml(width=3, height=2, targets=((2, 1),), failure_level=4, initial=(1, 0)), "a.toml"
    )
    bands = parse_scenario(banded(width=3, height=2, targets=((2, 1),), initial=(1, 0)), "b.toml")
    a = Checker((bp := _built(plain)).program).analyse(bp.instantiate({"q_gen": 0.15, "q_agg": 0.3}), 0.5)
    b = Checker((bb := _built(bands)).program).analyse(
        bb.instantiate({"q_gen_b0": 0.15, "q_gen_b1": 0.15, "q_agg": 0.3}), 0.5
    )
    for key in ("max_safety", "min_cost", "scheduler_safety", "scheduler_cost"):
        assert getattr(a, key).value == pytest.approx(getattr(b, key).value, rel=1e-9, abs=1e-12), key


def test_verify_instantiates_a_growth_scale_at_most_at_its_cap(tmp_path):
    """An estimate above cap / max(growth) would give a level a probability above the cap: verify
    uses the cap (and says so), a given value above it is refused."""
    from twinguard.verifier.core.errors import UsageError
    from twinguard.verifier.planning import estimates_for

    # a vague prior whose worst case lies far above the cap's bound 0.3 / 3 = 0.1
    s = parse_scenario(banded(gen="prior = { alpha = 2, beta = 3 }\ngrowth = [1, 1, 2, 3]\ncap = 0.3"), "sd.toml")
    est = estimates_for(s, ["q_gen", "q_agg"], estimator="worst")
    assert est["q_gen"]["value"] == pytest.approx(0.1) and est["q_gen"]["capped"] is True
    assert "capped" not in est["q_agg"]
    with pytest.raises(UsageError, match="above its growth law's cap"):
        estimates_for(s, ["q_gen", "q_agg"], fixed={"q_gen": 0.2})
