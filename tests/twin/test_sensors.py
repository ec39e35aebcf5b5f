"""The open strain-sensor model and the regularised inverse problem."""

import math

import numpy as np
import pytest

from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.twin.sensors import SensorModel

MODEL = SensorModel()


# ---- the forward model ----------------------------------------------------------------------------
def test_moment_matches_closed_form():
    L = MODEL.semi_span
    w0 = 4 * MODEL.lift / (math.pi * L)
    for x, m in zip(MODEL.gauge_positions, MODEL.moments):
        xi = x / L
        r = math.sqrt(1 - xi * xi)
        exact = w0 * L * L * (r**3 / 3 - xi * (math.pi / 4 - (xi * r + math.asin(xi)) / 2))
        assert m == pytest.approx(exact, rel=1e-9, abs=1e-12)


def test_gauges_per_region_and_strain_scale():
    assert MODEL._membership.sum(axis=1).tolist() == [5, 4]  # five gauges in the root region, four outboard
    e0 = MODEL.baseline_strains
    assert e0.shape == (24,) and np.all(np.diff(e0) < 0) and 600 < e0[0] < 800


def test_strains_vectorised_and_damage_only_in_regions():
    thetas = np.array([[0.0, 0.0], [0.3, 0.0], [0.0, 0.5], [0.8, 0.8], [0.25, 0.65]])
    batch = MODEL.strains(thetas)
    assert batch.shape == (5, 24)
    for th, row in zip(thetas, batch):
        np.testing.assert_array_equal(row, MODEL.strains(th))
    m = MODEL._membership.astype(bool)
    e0 = MODEL.baseline_strains
    e = MODEL.strains([0.3, 0.5])
    np.testing.assert_allclose(e[m[0]], e0[m[0]] / 0.7)
    np.testing.assert_allclose(e[m[1]], e0[m[1]] / 0.5)
    np.testing.assert_array_equal(e[~(m[0] | m[1])], e0[~(m[0] | m[1])])
    with pytest.raises(UsageError, match=r"\[0, 1\)"):
        MODEL.strains([1.0, 0.0])


def test_simulate_noise_statistics():
    rng = np.random.default_rng(5)
    obs = np.array([MODEL.simulate([0.2, 0.4], rng) for _ in range(4000)])
    resid = obs - MODEL.strains([0.2, 0.4])
    assert abs(resid.mean()) < 0.1
    assert resid.std() == pytest.approx(MODEL.sigma, rel=0.02)


# ---- the inverse problem --------------------------------------------------------------------------
@pytest.mark.parametrize("x0", [None, (0.4, 0.4), (0.0, 0.0), (0.8, 0.8)])
def test_noiseless_recovery_of_every_state(x0):
    for d in range(MODEL.n_states):
        assert MODEL.estimate(MODEL.strains(MODEL.theta_of(d)), x0=x0) == MODEL.levels_of(d), d


def test_lbfgsb_reaches_the_minimum():
    """From several starts the same minimiser, and no point of a fine grid does better."""
    rng = np.random.default_rng(11)
    g = np.linspace(0.0, MODEL.theta_max, 81)
    grid = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    F = MODEL.strains(grid)
    for d in rng.integers(0, MODEL.n_states, 12):
        obs = MODEL.simulate(MODEL.theta_of(int(d)), rng)
        sols = [MODEL.solve(obs, x0=x0) for x0 in (None, (0.4, 0.4), (0.0, 0.8), (0.8, 0.0))]
        best = sols[0]
        fbest = MODEL.objective(best, obs)
        for s in sols[1:]:
            assert np.max(np.abs(s - best)) < 1e-3
            assert MODEL.objective(s, obs) >= fbest - 1e-6 * max(1.0, fbest)
        fgrid = 0.5 * ((F - obs) ** 2).sum(axis=1) + MODEL.regularisation * np.linalg.norm(grid, axis=1)
        assert fbest <= fgrid.min() + 1e-9 * max(1.0, fbest)


def test_estimate_rejects_bad_observations():
    with pytest.raises(UsageError, match=r"shape \(24,\)"):
        MODEL.estimate(np.zeros(23))
    with pytest.raises(UsageError, match="NaN"):
        MODEL.estimate(np.full(24, np.nan))


# ---- SensorModel validation -----------------------------------------------------------------------
@pytest.mark.parametrize(
    "field,value",
    [
        ("semi_span", 0.0),
        ("youngs_modulus", -1.0),
        ("cap_width", float("nan")),
        ("depth_tip", 0),
        ("lift", -5.0),
        ("sigma", 0.0),
        ("sigma", "10"),
        ("level_step", 0.2),
        ("regularisation", -1.0),
        ("n_gauges", 1),
        ("levels", 2.5),
        ("n_realisations", 0),
        ("seed", -1),
        ("region1", (0.0, 0.3)),
        ("region1", (0.3, 0.1)),
        ("region2", (0.7, 1.0)),
        ("region2", (0.2, 0.4)),
        ("region2", (0.86, 0.87)),
        ("gauge_span", (0.5, 1.2)),
        ("region1", "abc"),
    ],
)
def test_validation_names_the_field(field, value):
    with pytest.raises(UsageError) as err:
        SensorModel(**{field: value})
    assert err.value.field == field
    assert field in str(err.value)


def test_from_mapping_and_key():
    m = SensorModel.from_mapping({"sigma": 10, "region1": [0.10, 0.30], "seed": 0})
    assert m == SensorModel() and m.region1 == (0.10, 0.30)
    assert m.key() == SensorModel().key() and len(m.key()) == 16
    assert SensorModel(sigma=5.0).key() != m.key()
    assert SensorModel(n_realisations=99).key() != m.key()
    with pytest.raises(UsageError, match="sigmaa"):
        SensorModel.from_mapping({"sigmaa": 3.0})
    with pytest.raises(UsageError, match="mapping"):
        SensorModel.from_mapping([("sigma", 3.0)])
