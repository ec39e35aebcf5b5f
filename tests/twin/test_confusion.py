"""The estimator's confusion matrix: the paper's accuracy, the cache on disk and its folder."""

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from tests.support import one_worker, valid
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.twin import confusion
from twinguard.verifier.twin.confusion import Confusion, confusion_matrix
from twinguard.verifier.twin.sensors import SensorModel, sensors_document

pytestmark = one_worker(__name__)


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("twin-cache")


@pytest.fixture(scope="module")
def paper_confusion(cache_dir):
    """The full 100 x 81 build at sigma = 10, once per module (~8 s)."""
    return confusion_matrix(SensorModel(), cache_dir=cache_dir)


# ---- the confusion matrix -------------------------------------------------------------------------
def test_paper_accuracy(paper_confusion):
    c = paper_confusion
    assert c.counts.shape == (81, 81) and np.all(c.counts.sum(axis=1) == 100)
    assert 0.72 <= c.accuracy <= 0.78, c.as_dict()["accuracy"]
    assert c.accuracy_z1 >= 0.99
    # every joint error is a z2 error (z1 is estimated perfectly): joint == z2 accuracy
    assert c.accuracy == pytest.approx(c.accuracy_z2, abs=0.01)
    z2 = c.accuracy_z2_by_level
    assert z2[-1] >= 0.95 and z2[0] < 0.8 and z2[1] < z2[-3]  # far worse at low damage


def test_accuracy_decreases_with_sigma():
    # 10 noisy realisations per state are enough to order them: 0.99 > 0.76 > 0.58 (30 give 0.99, 0.76, 0.57)
    acc = [
        confusion_matrix(SensorModel(sigma=s, n_realisations=10), use_cache=False).accuracy for s in (2.5, 10.0, 20.0)
    ]
    assert acc[0] > acc[1] > acc[2], acc
    assert acc[0] > 0.95 and acc[2] < 0.7


def test_cache_round_trip_and_corrupt_file(tmp_path):
    model = SensorModel(n_realisations=2, seed=3)
    calls = []
    first = confusion_matrix(model, cache_dir=tmp_path, progress=lambda d, t: calls.append((d, t)))
    assert first.source == "built" and calls[-1] == (162, 162)
    path = confusion.cache_path(model, tmp_path)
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
    assert confusion_matrix(model, cache_dir=tmp_path).source == "cache"  # the rebuilt file is good

    # a valid file of another model under this model's name is rejected too
    other = SensorModel(n_realisations=2, seed=4)
    confusion_matrix(other, cache_dir=tmp_path)
    confusion.cache_path(other, tmp_path).replace(path)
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


def test_explicit_cache_dir_wins_over_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("TWINGUARD_CACHE", str(tmp_path / "env"))
    model = SensorModel(n_realisations=1)
    built = confusion_matrix(model, cache_dir=tmp_path / "mine")
    assert built.path == tmp_path / "mine" / f"confusion-{model.key()}.npz" and built.path.exists()
    assert not (tmp_path / "env").exists()
    assert confusion.cache_path(model) == tmp_path / "env" / built.path.name


def test_default_cache_dir_without_environment(monkeypatch):
    monkeypatch.delenv("TWINGUARD_CACHE", raising=False)
    model = SensorModel(n_realisations=1)
    assert confusion.cache_path(model).parent == Path.home() / ".cache" / "twinguard"


def test_build_is_deterministic_and_uses_common_random_numbers():
    a = confusion.build_counts(SensorModel(n_realisations=2, seed=7))
    b = confusion.build_counts(SensorModel(n_realisations=2, seed=7))
    np.testing.assert_array_equal(a, b)
    # fewer realisations are a prefix of the same draws
    np.testing.assert_array_equal(
        confusion.noise_draws(SensorModel(n_realisations=3), 5)[:2],
        confusion.noise_draws(SensorModel(n_realisations=2), 5),
    )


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
    model = SensorModel()  # the sensors.json document (as `twinguard sensors` writes it) follows its schema
    valid(sensors_document(model, d, scenario="paper", source="built", sigma=model.sigma, realisations=30))


def test_confusion_component_accuracies():
    counts = np.zeros((81, 81), dtype=int)
    for d in range(81):
        i1, i2 = divmod(d, 9)
        counts[d, d] = 3
        counts[d, 9 * i1 + min(8, i2 + 1)] += 1  # one z2 error (except at the top level)
    c = Confusion(counts, 9)
    assert c.accuracy_z1 == 1.0
    assert c.accuracy_z2_by_level[:8] == pytest.approx([0.75] * 8) and c.accuracy_z2_by_level[8] == 1.0
    with pytest.raises(UsageError, match="shape"):
        Confusion(np.ones((80, 80), dtype=int), 9)
