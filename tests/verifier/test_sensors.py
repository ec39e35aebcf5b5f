"""The open strain-sensor model, the regularised inverse problem and the confusion matrix."""

import json
import math
import warnings

import numpy as np
import pytest

from generator.errors import UsageError
from verifier import sensors
from verifier.sensors import Confusion, SensorModel, confusion_matrix

MODEL = SensorModel()


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("twin-cache")


@pytest.fixture(scope="module")
def paper_confusion(cache_dir):
    """The full 100 x 81 build at sigma = 10, once per module (~8 s)."""
    return confusion_matrix(SensorModel(), cache_dir=cache_dir)


# ---- the forward model ----------------------------------------------------------------------------
def test_moment_matches_closed_form():
    L = MODEL.semi_span
    w0 = 4 * MODEL.lift / (math.pi * L)
    for x, m in zip(MODEL.gauge_positions, MODEL.moments):
        xi = x / L
        r = math.sqrt(1 - xi * xi)
        exact = w0 * L * L * (r ** 3 / 3 - xi * (math.pi / 4 - (xi * r + math.asin(xi)) / 2))
        assert m == pytest.approx(exact, rel=1e-9, abs=1e-12)


def test_gauges_per_region_and_strain_scale():
    assert MODEL._membership.sum(axis=1).tolist() == [5, 4]     # twin-facts: 5 near the root, 4 outboard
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


# ---- the confusion matrix -------------------------------------------------------------------------
def test_paper_accuracy(paper_confusion):
    c = paper_confusion
    assert c.counts.shape == (81, 81) and np.all(c.counts.sum(axis=1) == 100)
    assert 0.72 <= c.accuracy <= 0.78, c.as_dict()["accuracy"]
    assert c.accuracy_z1 >= 0.99
    # every joint error is a z2 error (z1 is estimated perfectly): joint == z2 accuracy
    assert c.accuracy == pytest.approx(c.accuracy_z2, abs=0.01)
    z2 = c.accuracy_z2_by_level
    assert z2[-1] >= 0.95 and z2[0] < 0.8 and z2[1] < z2[-3]    # far worse at low damage


def test_accuracy_decreases_with_sigma():
    acc = [confusion_matrix(SensorModel(sigma=s, n_realisations=30), use_cache=False).accuracy
           for s in (2.5, 10.0, 20.0)]
    assert acc[0] > acc[1] > acc[2], acc
    assert acc[0] > 0.95 and acc[2] < 0.7


def test_cache_round_trip_and_corrupt_file(tmp_path):
    model = SensorModel(n_realisations=2, seed=3)
    calls = []
    first = confusion_matrix(model, cache_dir=tmp_path, progress=lambda d, t: calls.append((d, t)))
    assert first.source == "built" and calls[-1] == (162, 162)
    path = sensors.cache_path(model, tmp_path)
    assert path.exists() and model.key() in path.name
    second = confusion_matrix(model, cache_dir=tmp_path)
    assert second.source == "cache"
    np.testing.assert_array_equal(first.counts, second.counts)
    np.testing.assert_array_equal(first.matrix, second.matrix)

    path.write_bytes(b"not an npz file")
    with pytest.warns(RuntimeWarning, match="rebuilding"):
        third = confusion_matrix(model, cache_dir=tmp_path)
    assert third.source == "built"
    np.testing.assert_array_equal(first.counts, third.counts)
    assert confusion_matrix(model, cache_dir=tmp_path).source == "cache"   # the rebuilt file is good

    # a valid file of another model under this model's name is rejected too
    other = SensorModel(n_realisations=2, seed=4)
    confusion_matrix(other, cache_dir=tmp_path)
    sensors.cache_path(other, tmp_path).replace(path)
    with pytest.warns(RuntimeWarning, match="does not match"):
        assert confusion_matrix(model, cache_dir=tmp_path).source == "built"


def test_cache_reuses_the_session_build(paper_confusion, cache_dir):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = confusion_matrix(SensorModel(), cache_dir=cache_dir)
    assert again.source == "cache"
    np.testing.assert_array_equal(again.counts, paper_confusion.counts)


def test_cache_dir_from_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("TWINGUARD_CACHE", str(tmp_path / "env"))
    model = SensorModel(n_realisations=1)
    confusion_matrix(model)
    assert (tmp_path / "env" / f"confusion-{model.key()}.npz").exists()


def test_build_is_deterministic_and_uses_common_random_numbers():
    a = sensors.build_counts(SensorModel(n_realisations=2, seed=7))
    b = sensors.build_counts(SensorModel(n_realisations=2, seed=7))
    np.testing.assert_array_equal(a, b)
    # fewer realisations are a prefix of the same draws
    np.testing.assert_array_equal(sensors.noise_draws(SensorModel(n_realisations=3), 5)[:2],
                                  sensors.noise_draws(SensorModel(n_realisations=2), 5))


def test_likelihood_smoothed(paper_confusion):
    C = paper_confusion.likelihood()
    assert C.shape == (81, 81)
    assert np.all(C > 0)
    np.testing.assert_allclose(C.sum(axis=0), 1.0, atol=1e-12)
    np.testing.assert_allclose(C.T, (paper_confusion.matrix + 1e-3 / 81) / (1 + 1e-3))
    with pytest.raises(UsageError, match="smoothing"):
        paper_confusion.likelihood(0.0)


def test_as_dict_is_json(paper_confusion):
    d = json.loads(json.dumps(paper_confusion.as_dict()))
    assert d["accuracy"] == paper_confusion.accuracy and len(d["accuracy_z2_by_level"]) == 9
    assert d["key"] == SensorModel().key()


def test_confusion_component_accuracies():
    counts = np.zeros((81, 81), dtype=int)
    for d in range(81):
        i1, i2 = divmod(d, 9)
        counts[d, d] = 3
        counts[d, 9 * i1 + min(8, i2 + 1)] += 1      # one z2 error (except at the top level)
    c = Confusion(counts, 9)
    assert c.accuracy_z1 == 1.0
    assert c.accuracy_z2_by_level[:8] == pytest.approx([0.75] * 8) and c.accuracy_z2_by_level[8] == 1.0
    with pytest.raises(UsageError, match="shape"):
        Confusion(np.ones((80, 80), dtype=int), 9)


# ---- SensorModel validation -----------------------------------------------------------------------
@pytest.mark.parametrize("field,value", [
    ("semi_span", 0.0), ("youngs_modulus", -1.0), ("cap_width", float("nan")), ("depth_tip", 0),
    ("lift", -5.0), ("sigma", 0.0), ("sigma", "10"), ("level_step", 0.2), ("regularisation", -1.0),
    ("n_gauges", 1), ("levels", 2.5), ("n_realisations", 0), ("seed", -1),
    ("region1", (0.0, 0.3)), ("region1", (0.3, 0.1)), ("region2", (0.7, 1.0)), ("region2", (0.2, 0.4)),
    ("region2", (0.86, 0.87)), ("gauge_span", (0.5, 1.2)), ("region1", "abc"),
])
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
