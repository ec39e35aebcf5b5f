"""The prediction as a module: predict_mission's result on a tiny mission, the pgmpy engine, the
action table, parse_belief and the prediction.json document."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.support import valid, write_scenario
from twinguard.generator import Scenario, load_scenario
from twinguard.verifier.core import schemas
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.twin import network
from twinguard.verifier.twin.prediction import (
    IDLE,
    parse_belief,
    predict_mission,
    prediction_document,
    write_prediction,
)

Q = {"q_gen": 0.1, "q_agg": 0.3}
HORIZON = 6


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tiny")
    return load_scenario(write_scenario(folder, width=3, height=3, failure_level=3)), folder


@pytest.fixture(scope="module")
def belief(tiny):
    s, _ = tiny
    return parse_belief([(0, 0, 0.6), (1, 0, 0.3), (0, 1, 0.1)], s)


@pytest.fixture(scope="module")
def result(tiny, belief):
    s, folder = tiny
    return predict_mission(s, Q, belief, HORIZON, folder / "numpy")


def test_marginals_are_distributions(result):
    levels = result["levels"]
    assert levels == 4 and result["classes"] == ["q_gen", "q_agg", IDLE]
    for key in ("marginals", "network_marginals"):
        m = np.array(result[key])
        assert m.shape == (HORIZON + 1, levels * levels)
        assert np.all(m >= -1e-15)
        np.testing.assert_allclose(m.sum(axis=1), 1.0, atol=1e-12)
    pis = np.array(result["policy_by_step"])
    assert pis.shape == (HORIZON, 3, levels * levels)
    np.testing.assert_allclose(pis.sum(axis=1), 1.0, atol=1e-12)


def test_the_prediction_starts_at_the_belief(result, belief):
    start = np.array(result["marginals"][0])
    expected = np.zeros_like(start)
    for (i1, i2), p in belief.items():
        expected[network.state_index(i1, i2, result["levels"])] = p
    np.testing.assert_allclose(start, expected, atol=1e-15)
    assert result["belief"] == [[0, 0, 0.6], [0, 1, 0.1], [1, 0, 0.3]]


def test_damage_and_failure_never_decrease(result):
    lv = np.array(result["expected_level"])
    assert lv.shape == (HORIZON + 1, 2)
    assert np.all(np.diff(lv, axis=0) >= -1e-12)
    fail = np.array(result["failure_probability"])
    assert np.all(np.diff(fail) >= -1e-12) and fail[0] == 0.0 and fail[-1] > 0.0
    # the summaries are those of the chain's marginals
    pred = network.Prediction(np.array(result["marginals"]), result["levels"])
    np.testing.assert_array_equal(lv, pred.expected_level)


def test_result_is_the_documented_data(result):
    assert result["schema"] == schemas.PREDICTION
    assert result["q"] == Q and result["horizon"] == HORIZON and "engine" not in result
    assert set(result["model"]) == {"states", "transitions", "choices"}
    json.dumps(result, allow_nan=False)


def test_network_equals_chain_while_no_wing_can_fail(tiny):
    s, folder = tiny
    r = predict_mission(s, Q, parse_belief(None, s), 2, folder / "short")
    assert max(r["failure_probability"]) == 0.0
    assert r["max_network_difference"] < 1e-12


def test_pgmpy_engine_gives_the_numpy_marginals(tiny, belief, result):
    s, folder = tiny
    r = predict_mission(s, Q, belief, HORIZON, folder / "pgmpy", engine="pgmpy")
    assert r["engine"] == "pgmpy"
    diff = np.abs(np.array(r["network_marginals"]) - np.array(result["network_marginals"])).max()
    assert diff < 1e-12
    assert r["max_network_difference"] == pytest.approx(result["max_network_difference"], abs=1e-12)
    same = set(result) - {"seconds", "network_marginals", "max_network_difference"}
    assert {k: r[k] for k in same} == {k: result[k] for k in same}
    keys = list(r)
    assert keys[keys.index("network_marginals") + 1] == "engine"  # recorded beside what it computed
    assert [k for k in keys if k != "engine"] == list(result)


def test_bad_engine_horizon_and_q(tiny, belief):
    s, folder = tiny
    with pytest.raises(UsageError, match="engine"):
        predict_mission(s, Q, belief, 3, folder / "e", engine="torch")
    with pytest.raises(UsageError, match="horizon"):
        predict_mission(s, Q, belief, -1, folder / "e")
    with pytest.raises(UsageError, match="no value for q_agg"):
        predict_mission(s, {"q_gen": 0.1}, belief, 3, folder / "e")
    with pytest.raises(UsageError, match="strictly inside"):
        predict_mission(s, {"q_gen": 0.1, "q_agg": 0.0}, belief, 3, folder / "e")


def test_an_action_missing_from_the_action_table_is_an_error(tiny, belief, monkeypatch):
    s, folder = tiny
    full = Scenario.actions

    def without_aggressive(self):
        return {a: e for a, e in full(self).items() if e["manoeuvre"] != "aggressive"}

    monkeypatch.setattr(Scenario, "actions", without_aggressive)
    with pytest.raises(UsageError, match=r"action 'aggressive_\w+' is not a manoeuvre"):
        predict_mission(s, Q, belief, 3, folder / "missing")


def test_the_class_comes_from_the_action_table(tiny, belief, monkeypatch):
    """Swap the parameters in the table: the policy's classes follow the table, not the names."""
    s, folder = tiny
    full = Scenario.actions
    swap = {"q_gen": "q_agg", "q_agg": "q_gen"}

    def swapped(self):
        return {a: {**e, "parameter": swap[e["parameter"]]} for a, e in full(self).items()}

    normal = predict_mission(s, Q, belief, 3, folder / "normal")
    monkeypatch.setattr(Scenario, "actions", swapped)
    crossed = predict_mission(s, Q, belief, 3, folder / "crossed")
    pis, crossed_pis = np.array(normal["policy_by_step"]), np.array(crossed["policy_by_step"])
    np.testing.assert_array_equal(crossed_pis[:, [1, 0, 2]], pis)
    assert crossed["marginals"] == normal["marginals"]  # the chain itself does not change


def test_parse_belief(tiny):
    s, _ = tiny
    assert parse_belief(None, s) == {(0, 0): 1.0} == parse_belief([], s)
    assert parse_belief([(0, 1, 0.25), (0, 1, 0.25), (2, 2, 0.5)], s) == {(0, 1): 0.5, (2, 2): 0.5}
    with pytest.raises(UsageError, match="sum to 0.9"):
        parse_belief([(0, 0, 0.5), (0, 1, 0.4)], s)
    with pytest.raises(UsageError, match="sum to 1.1"):
        parse_belief([(0, 0, 0.5), (0, 1, 0.6)], s)
    with pytest.raises(UsageError, match=r"levels must lie in 0\.\.2"):
        parse_belief([(3, 0, 1.0)], s)  # the failure level is no belief
    with pytest.raises(UsageError, match=r"levels must lie in 0\.\.2"):
        parse_belief([(0, -1, 1.0)], s)
    with pytest.raises(UsageError, match="not a probability"):
        parse_belief([(0, 0, 1.5), (0, 1, -0.5)], s)


def test_write_prediction_writes_only_the_json(result, tmp_path):
    out = tmp_path / "out"
    path = write_prediction(result, out, [0, 3, HORIZON])
    assert path == out / "prediction.json" and sorted(p.name for p in out.iterdir()) == ["prediction.json"]
    text = path.read_text(encoding="utf-8")
    assert text.endswith("\n") and text.count("\n") == 1
    doc = valid(path)
    assert doc == json.loads(json.dumps(prediction_document(result, [0, 3, HORIZON])))
    assert doc["times"] == [0, 3, HORIZON]
    assert doc["selected"] == {str(t): result["marginals"][t] for t in (0, 3, HORIZON)}
    assert {k: doc[k] for k in result} == json.loads(json.dumps(result))
    with pytest.raises(UsageError, match="outside 0..6"):
        write_prediction(result, tmp_path / "bad", [0, 7])
    assert not (tmp_path / "bad").exists()
