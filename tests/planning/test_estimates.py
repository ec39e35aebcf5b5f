"""The values a model is instantiated with (twinguard.verifier.planning.estimates.estimates_for)."""

import pytest

from tests.support import scenario_toml
from twinguard.generator import parse_scenario
from twinguard.verifier.core import options, risk
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.planning import estimates_for

PARAMS = ["q_gen", "q_agg"]


@pytest.fixture(scope="module")
def scenario():
    return parse_scenario(scenario_toml(prior_gen=(2, 20), prior_agg=(3, 9), estimator="cvar", alpha=0.25), "tiny.toml")


def test_the_scenarios_estimator_of_each_prior(scenario):
    est = estimates_for(scenario, PARAMS)
    assert list(est) == PARAMS
    assert est["q_gen"]["value"] == pytest.approx(risk.cvar(risk.Beta(2, 20), 0.25), rel=1e-12)
    assert est["q_agg"]["value"] == pytest.approx(risk.cvar(risk.Beta(3, 9), 0.25), rel=1e-12)
    assert est["q_gen"] == {
        "value": est["q_gen"]["value"],
        "estimator": "cvar",
        "alpha": 0.25,
        "epsilon": 0.01,
        "level": 0.25,
        "prior": {"alpha": 2, "beta": 20},
        "posterior": {"alpha": 2, "beta": 20},
    }
    assert est["q_gen"]["value"] > risk.mean(risk.Beta(2, 20))  # an upper-tail measure


@pytest.mark.parametrize(
    "estimator, level", [("mean", None), ("map", None), ("var", 0.1), ("cvar", 0.1), ("worst", 0.05)]
)
def test_an_estimator_given_per_call(scenario, estimator, level):
    est = estimates_for(scenario, PARAMS, estimator=estimator, alpha=0.1, epsilon=0.05)
    d = risk.Beta(2, 20)
    assert est["q_gen"]["value"] == pytest.approx(risk.estimate(d, estimator, alpha=0.1, epsilon=0.05), rel=1e-12)
    assert est["q_gen"]["estimator"] == estimator and est["q_gen"]["level"] == level
    assert est["q_gen"]["alpha"] == 0.1 and est["q_gen"]["epsilon"] == 0.05


def test_closed_forms_of_mean_and_map(scenario):
    assert estimates_for(scenario, PARAMS, estimator="mean")["q_agg"]["value"] == pytest.approx(3 / 12)
    assert estimates_for(scenario, PARAMS, estimator="map")["q_agg"]["value"] == pytest.approx(2 / 10)


def test_fixed_values_override_the_estimator(scenario):
    est = estimates_for(scenario, PARAMS, fixed={"q_gen": 0.125})
    assert est["q_gen"]["value"] == 0.125 and est["q_gen"]["estimator"] == "fixed" and est["q_gen"]["level"] is None
    assert est["q_gen"]["prior"] == {"alpha": 2, "beta": 20}  # still reported
    assert est["q_agg"]["estimator"] == "cvar"
    assert est["q_agg"]["value"] == pytest.approx(risk.cvar(risk.Beta(3, 9), 0.25))


def test_a_posterior_replaces_the_prior(scenario):
    post = risk.posterior(risk.Beta(2, 20), [1, 0, 0, 1, 1])
    est = estimates_for(scenario, PARAMS, posteriors={"q_gen": post})
    assert est["q_gen"]["value"] == pytest.approx(risk.cvar(post, 0.25), rel=1e-12)
    assert est["q_gen"]["posterior"] == {"alpha": 5, "beta": 22}
    assert est["q_gen"]["prior"] == {"alpha": 2, "beta": 20}
    assert est["q_gen"]["value"] != pytest.approx(estimates_for(scenario, PARAMS)["q_gen"]["value"])
    assert est["q_agg"]["posterior"] == est["q_agg"]["prior"]


def test_a_fixed_value_wins_over_a_posterior(scenario):
    est = estimates_for(scenario, PARAMS, fixed={"q_gen": 0.5}, posteriors={"q_gen": risk.Beta(5, 5)})
    assert est["q_gen"]["value"] == 0.5 and est["q_gen"]["posterior"] == {"alpha": 5, "beta": 5}


def test_estimator_fixed_needs_every_value(scenario):
    with pytest.raises(UsageError, match="estimator 'fixed' needs a value for q_agg") as e:
        estimates_for(scenario, PARAMS, estimator="fixed", fixed={"q_gen": 0.1})
    assert "--q-agg" in e.value.hint
    est = estimates_for(scenario, PARAMS, estimator="fixed", fixed={"q_gen": 0.1, "q_agg": 0.2})
    assert {k: v["value"] for k, v in est.items()} == {"q_gen": 0.1, "q_agg": 0.2}


def test_a_prism_file_without_priors_needs_fixed_values():
    with pytest.raises(UsageError, match="m.prism has no priors .* so parameter p needs a value") as e:
        estimates_for(None, ["p"], source="m.prism")
    assert "--param p=Q" in e.value.hint and "--posterior p=A:B" in e.value.hint
    with pytest.raises(UsageError, match="parameter p has no prior"):
        estimates_for(None, ["p"], estimator="cvar")
    est = estimates_for(None, ["p", "r"], fixed={"p": 0.3, "r": 0.0})
    assert est["p"] == {
        "value": 0.3,
        "estimator": "fixed",
        "alpha": options.DEFAULT_ALPHA,
        "epsilon": options.DEFAULT_EPSILON,
        "level": None,
        "prior": None,
        "posterior": None,
    }
    assert est["r"]["value"] == 0.0
    assert estimates_for(None, []) == {}


def test_a_prism_file_with_a_posterior_given(scenario):
    est = estimates_for(None, ["p"], estimator="mean", posteriors={"p": risk.Beta(1, 3)})
    assert est["p"]["value"] == pytest.approx(0.25) and est["p"]["prior"] is None


@pytest.mark.parametrize(
    "kw", [{"fixed": {"q_x": 0.1}}, {"posteriors": {"q_x": risk.Beta(1, 1)}}, {"fixed": {"q_gen": 0.1, "q_x": 0.2}}]
)
def test_unknown_parameter_names_are_refused(scenario, kw):
    with pytest.raises(UsageError, match="q_x is not a parameter of this model") as e:
        estimates_for(scenario, PARAMS, **kw)
    assert e.value.hint == "parameters: q_gen, q_agg"


def test_unknown_names_are_refused_for_a_model_without_parameters():
    with pytest.raises(UsageError, match="p is not a parameter") as e:
        estimates_for(None, [], fixed={"p": 0.5})
    assert e.value.hint == "parameters: none"


def test_an_unknown_estimator_is_refused(scenario):
    with pytest.raises(UsageError, match="unknown estimator 'median'"):
        estimates_for(scenario, PARAMS, estimator="median")


def test_only_the_parameters_asked_for(scenario):
    est = estimates_for(scenario, ["q_agg"])
    assert list(est) == ["q_agg"]
