"""Where a parameter may be probed (issue 24, item 8): a growth law whose largest factor exceeds 2
made every prober instantiate the model outside its admissible range (q = 0.5 gives 3q = 1.5), so
``evaluate --region`` and ``verify --estimator robust`` exited 2. One rule now (storm._ranges):
each parameter's admissible range is read from the program, and every probe lies strictly inside
it. The ranges are re-checked against the scenario's own laws and against Storm's instantiations."""

from __future__ import annotations

import math
import re
from fractions import Fraction

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.support import scenario_toml
from twinguard.generator import parse_scenario, write_model
from twinguard.verifier import storm
from twinguard.verifier.cli import main
from twinguard.verifier.core.errors import ModelError
from twinguard.verifier.core.risk import Beta
from twinguard.verifier.planning import credible_box
from twinguard.verifier.planning.affine import AffineModel


def growth(gen: str, agg: str | None = None, **kw) -> str:
    """A scenario text whose q_gen (and q_agg) follow a growth law ("growth = [...]" lines)."""
    text = scenario_toml(**kw)
    text = re.sub(r"(\[parameters\.q_gen\]\n[^\n]*)", rf"\1\n{gen}", text)
    return re.sub(r"(\[parameters\.q_agg\]\n[^\n]*)", rf"\1\n{agg}", text) if agg else text


def built_of(tmp_path, text: str, **kw):
    scenario = parse_scenario(text, str(tmp_path / "g.toml"))
    prism, _ = write_model(scenario, tmp_path, force=True)
    return scenario, storm.build(prism, **kw)


LAWS = [
    ("growth = [1, 2, 3]", None),
    ("growth = [1, 1.5, 4]\ncap = 0.8", "growth = [0.5, 1, 2.5]"),
    ("growth = [1, 1, 2]", "growth = [2, 2, 2]"),
    ("growth = [0.5, 0.75, 1]", None),
]


@pytest.mark.parametrize("gen, agg", LAWS)
def test_the_admissible_range_is_one_over_the_largest_factor(tmp_path, gen, agg):
    scenario, built = built_of(tmp_path, growth(gen, agg))
    for name in built.parameters:
        law = scenario.law(name)
        lo, hi = built.ranges[name]
        assert lo == 0 and hi == min(Fraction(1), 1 / Fraction(str(max(law.factors))))
        assert law.scale_max <= float(hi)  # the scenario's cap lies inside (estimates are capped there)
        assert 0 < built.probe()[name] < float(hi)


@pytest.mark.parametrize("gen, agg", LAWS)
def test_storm_accepts_every_probe_and_refuses_a_value_beyond_the_range(tmp_path, gen, agg):
    _, built = built_of(tmp_path, growth(gen, agg))  # not "by construction": every row is checked
    for t in (0.5, 0.625, 1.0):
        built.instantiate(built.probe(t), keep_structure=True)
    for name in built.parameters:
        hi = float(built.ranges[name][1])
        if hi < 1:
            beyond = {**built.probe(), name: min(1.0, hi * 1.01)}
            with pytest.raises(ModelError, match="not a distribution"):
                built.instantiate(beyond, keep_structure=True)


def test_a_range_ending_at_one_is_probed_where_it_always_was(tmp_path):
    _, built = built_of(tmp_path, scenario_toml())
    assert built.probe() == {"q_gen": 0.5, "q_agg": 0.5}
    assert built.probe(0.5) == {"q_gen": 0.25, "q_agg": 0.25}
    assert built.probe(0.625) == {"q_gen": 0.3125, "q_agg": 0.3125}


@settings(max_examples=12, deadline=None)
@given(st.data())
def test_the_affine_arrays_of_a_steep_growth_law_are_storms_instantiations(tmp_path_factory, data):
    tmp_path = tmp_path_factory.mktemp("affine")
    _, built = built_of(tmp_path, growth("growth = [1, 2, 3]", "growth = [1, 3, 5]"), stochastic_by_construction=True)
    am = AffineModel.of(built)  # failed before: "not affine" / not a distribution at q = 0.5
    q = {n: data.draw(st.floats(1e-6, float(built.ranges[n][1]) * 0.999)) for n in built.parameters}
    arrays = storm.export_arrays(built.instantiate(q, keep_structure=True), rewards=("cost",))
    assert np.allclose(am.matrix(q).data, arrays.matrix.data, rtol=0, atol=4 * np.finfo(float).eps)
    assert np.allclose(am.costs(q), arrays.rewards["cost"], rtol=1e-12)


def test_a_credible_box_is_cut_to_the_admissible_range():
    posterior = Beta(2, 3)  # most of its mass above 1/3
    ranges = {"q": (Fraction(0), Fraction(1, 3))}
    box = credible_box({"q": posterior}, 0.95, ranges)
    lo, hi = box.parameters["q"]
    assert 0 < lo <= hi < 1 / 3
    assert box.mass < 0.95  # what is left of the posterior inside the model
    assert math.isclose(box.mass, posterior_mass(posterior, lo, hi), rel_tol=1e-9)


def posterior_mass(d: Beta, lo: float, hi: float) -> float:
    from scipy.stats import beta

    return float(beta.cdf(hi, d.a, d.b) - beta.cdf(lo, d.a, d.b))


STEEP = dict(width=3, height=3, failure_level=3, failure_cost=200, prior_gen=(2, 66), prior_agg=(2, 20))


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_evaluate_region_and_robust_verify_work_on_a_steep_growth_law(tmp_path):
    scenario = tmp_path / "steep.toml"
    scenario.write_text(growth("growth = [1, 2, 3]", "growth = [1, 2, 3]", **STEEP))
    out = tmp_path / "run"
    r = run("verify", scenario, "--out", out, "--no-html")
    assert r.exit_code in (0, 1), r.output
    r = run("evaluate", out, "--region", "0.01<=q_gen<=0.05,0.05<=q_agg<=0.2", "--json")
    assert r.exit_code == 0, r.output  # was 2: "the probabilities ... at q_gen=0.5 ... are not a distribution"
    r = run("verify", scenario, "--estimator", "robust", "--out", tmp_path / "robust", "--no-html")
    assert r.exit_code in (0, 1, 3), r.output  # was 2 for the same reason
    r = run("evaluate", out, "--region", "0.01<=q_gen<=0.05,0.05<=q_agg<=0.4")
    assert r.exit_code == 2
    assert "q_agg in [0.05, 0.4] leaves its admissible range (0, 0.333333)" in r.output
