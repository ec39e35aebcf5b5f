"""``twinguard predict MODEL.prism`` (issue 25): the distribution of the named variables, the
mission's status and each parameter's expected trials, step by step, under the min-cost policy at
the priors' estimates. Checked against an independent computation: the step's outcomes enumerated
path by path from the model's exact polynomials (:meth:`StepRule.probability`, not the instantiated
matrix the prediction multiplies), and the trials counted from each enumerated step."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import pytest
from click.testing import CliRunner

from twinguard.generator.scenario import models_dir
from twinguard.generator.twin import load_twin
from twinguard.verifier import storm
from twinguard.verifier.cli import main
from twinguard.verifier.core import schemas
from twinguard.verifier.core.validate import validate_file
from twinguard.verifier.monitor import MissionModel
from twinguard.verifier.monitor.prediction import predict_model

ROVER = models_dir() / "rover.prism"
TWIN = models_dir() / "rover.toml"
Q = {"q_slip": 0.2, "q_wear": 0.08, "q_heat": 0.15}
HORIZON = 4


@pytest.fixture(scope="module")
def model(tmp_path_factory) -> MissionModel:
    twin = load_twin(TWIN).with_options(constants={"N": "5"})
    return MissionModel(twin, tmp_path_factory.mktemp("rover-predict"))


def _by_enumeration(mm: MissionModel, q: dict[str, float], horizon: int):
    """The state distribution after each step and the expected trials, from the polynomials."""
    mdp = mm.built.instantiate(q, keep_structure=True)
    n = len(mm.groups) - 1
    choice = storm.scheduler_choices(mm.checker.scheduler(mdp, "min_cost"), n)
    values = [q[p] for p in mm.parameters]
    dist = {mm.init: 1.0}
    out, trials = [dict(dist)], {p: [0.0, 0.0] for p in mm.parameters}
    history = [{p: (0.0, 0.0) for p in mm.parameters}]
    for _ in range(horizon):
        nxt: dict[int, float] = defaultdict(float)
        for s, w in dist.items():
            if mm.done[s]:
                nxt[s] += w
                continue
            c = int(mm.groups[s] + choice[s])
            for s2 in mm.outcomes(c):
                p = float(mm.rule.probability(c, s2)(values))
                nxt[s2] += w * p
                for tr in mm.trials(c, s2):
                    trials[tr.parameter][0 if tr.y else 1] += w * p
        dist = dict(nxt)
        out.append(dist)
        history.append({p: (a, b) for p, (a, b) in trials.items()})
    return out, history


def test_the_prediction_is_the_chain_enumerated_path_by_path(model):
    mm = model
    got = predict_model(mm, Q, ["x", "w"], HORIZON)
    dists, trials = _by_enumeration(mm, Q, HORIZON)
    xi, wi = mm.variables.index("x"), mm.variables.index("w")
    for t, dist in enumerate(dists):
        assert sum(dist.values()) == pytest.approx(1.0, abs=1e-12)
        for var, col in (("x", xi), ("w", wi)):
            want = defaultdict(float)
            for s, p in dist.items():
                want[int(mm.table[s, col])] += p
            shown = dict(zip(got["values"][var], got["distributions"][var][t]))
            assert set(shown) >= {v for v, p in want.items() if p > 0}
            for v, p in shown.items():
                assert p == pytest.approx(want.get(v, 0.0), abs=1e-12), (t, var, v)
            assert got["expected"][var][t] == pytest.approx(sum(v * p for v, p in want.items()), abs=1e-12)
        assert got["status"]["goal"][t] == pytest.approx(sum(p for s, p in dist.items() if mm.goal[s]), abs=1e-12)
        assert got["status"]["flying"][t] == pytest.approx(sum(p for s, p in dist.items() if not mm.done[s]), abs=1e-12)
        for p in mm.parameters:
            assert got["expected_trials"][p]["successes"][t] == pytest.approx(trials[t][p][0], abs=1e-12)
            assert got["expected_trials"][p]["failures"][t] == pytest.approx(trials[t][p][1], abs=1e-12)
    # the rover's fast drives teach every parameter within a few steps
    assert all(got["expected_trials"][p]["failures"][HORIZON] > 0 for p in mm.parameters)
    assert got["start"] == mm.valuation(mm.init) and got["q"] == Q


def test_a_longer_horizon_ends_the_mission_and_keeps_its_probability(model):
    got = predict_model(model, Q, None, 40)
    st = got["status"]
    assert got["variables"] == model.variables  # none named: every variable
    for t in range(41):
        assert st["goal"][t] + st["crash"][t] + st["done"][t] + st["flying"][t] == pytest.approx(1.0, abs=1e-12)
        if t:
            assert st["goal"][t] >= st["goal"][t - 1] - 1e-15 and st["crash"][t] >= st["crash"][t - 1] - 1e-15
    assert st["flying"][40] < 1e-6 and st["goal"][40] > 0.5


def _run(args: list) -> tuple[int, str]:
    r = CliRunner().invoke(main, [str(a) for a in args])
    return r.exit_code, r.output


def test_predict_a_prism_model_from_its_twin_file(tmp_path):
    twin = tmp_path / "rover.toml"
    twin.write_text(
        TWIN.read_text().replace('model = "rover.prism"', f"model = {json.dumps(str(ROVER))}")
        + '\n[predict]\nvariables = ["x", "h"]\n'
    )
    out = tmp_path / "out"
    code, text = _run(["predict", ROVER, "--twin", twin, "--const", "N=5", "--horizon", 6, "--out", out])
    assert code == 0, text
    assert "P(goal)" in text and "E[x]" in text and "E[h]" in text and "q_slip:" in text
    path = out / "prediction.json"
    assert validate_file(path) == schemas.MODEL_PREDICTION
    doc = json.loads(path.read_text())
    assert doc["variables"] == ["x", "h"] and doc["times"] == [0, 3, 6]
    # the estimates are the twin's estimator (CVaR) of its priors, above each prior's mean
    assert all(doc["q"][p] > a / (a + b) for p, (a, b) in {"q_slip": (2, 10), "q_wear": (2, 30)}.items())
    # --param fixes a parameter (no longer one of the model's), --variables overrides the twin file
    code, text = _run(
        ["predict", ROVER, "--twin", twin, "--const", "N=5", "--param", "q_heat=0.1", "--variables", "w",
         "--horizon", 2, "--out", tmp_path / "out2", "--json"]
    )  # fmt: skip
    assert code == 0, text
    doc = json.loads(text[text.index("{") :])  # stdout: the document (the progress line is stderr's)
    assert doc["variables"] == ["w"] and set(doc["q"]) == {"q_slip", "q_wear"}


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--variables", "x,speed"], "--variables speed: not a variable of the model"),
        (["--belief", "0,0=1"], "--belief is for a scenario"),
        (["--engine", "pgmpy"], "--engine is for a scenario"),
        (["--posterior", "q_slip=2:10"], "q_wear, q_heat have no prior"),
    ],
)
def test_bad_input_to_a_prism_prediction_is_refused_naming_it(tmp_path, extra, words):
    args = ["predict", ROVER, "--const", "N=4", "--horizon", 2, "--out", tmp_path / "o", *extra]
    if "--posterior" not in extra:
        args[2:2] = ["--twin", TWIN]
    code, text = _run(args)
    assert code == 2 and words in text and "Traceback" not in text, text


def test_a_scenario_prediction_refuses_the_prism_options(tmp_path):
    code, text = _run(["predict", "uav_delivery", "--variables", "x", "--out", tmp_path / "o"])
    assert code == 2 and "--variables are for a PRISM model" in text, text
    code, text = _run(["predict", "uav_delivery", "--from-state", "x=1", "--out", tmp_path / "o"])
    assert code == 2 and "--from-state are for a PRISM model" in text, text
    assert not Path(tmp_path / "o").exists()
