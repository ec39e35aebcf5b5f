"""The digital twin in the loop: strain sensing in the monitor, expected trial counts, resume with
the filter, the sensors and predict commands, and prediction = the policy's own damage marginal."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.support import write_scenario
from twinguard.generator import load_scenario
from twinguard.verifier import twin
from twinguard.verifier.cli import main
from twinguard.verifier.core.missionlog import strip_volatile
from twinguard.verifier.monitor import Mission, MissionModel, MonitorOptions
from twinguard.verifier.twin.prediction import parse_belief, predict_mission

MISSION = dict(
    name="sensed",
    width=4,
    height=4,
    targets=((3, 3),),
    no_fly=((1, 1),),
    initial=(0, 0),
    failure_level=3,
    prior_gen=(2, 20),
    prior_agg=(2, 8),
    threshold=0.5,
    true_gen=0.2,
    true_agg=0.4,
    failure_cost=200,
)


@pytest.fixture(scope="module", autouse=True)
def cache(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("TWINGUARD_CACHE", str(tmp_path_factory.mktemp("cache")))
    yield
    mp.undo()


def _scenario(folder: Path, sensors: str = "", **kw):
    extra = "[monitor]\nsensing = \"strain\"\n" + (f"[sensors]\n{sensors}" if sensors else "")
    return write_scenario(folder, **{**MISSION, **kw, "extra": extra})


@pytest.fixture(scope="module")
def sensed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sensed")
    path = _scenario(folder, "n_realisations = 40\n")
    s = load_scenario(path)
    return path, s, MissionModel(s, folder / "work")


def fly(mm, s, log, **kw):
    Mission(mm, MonitorOptions(**kw).resolve(s, mm.parameters), log).run()
    return [json.loads(x) for x in log.read_text().splitlines()]


def steps(records):
    return [r for r in records if r["kind"] == "step"]


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 5000))
def test_sensed_mission_counts_expected_trials(sensed, tmp_path_factory, seed):
    path, s, mm = sensed
    records = fly(mm, s, tmp_path_factory.mktemp("m") / "log.jsonl", seed=seed)
    prior = {p: (s.parameters[p].prior.alpha, s.parameters[p].prior.beta) for p in mm.parameters}
    a = {p: prior[p][0] for p in prior}
    b = {p: prior[p][1] for p in prior}
    for r in steps(records):
        obs = r["observation"]
        assert "twin" in r
        if obs:
            for y, w in zip(obs["trials"], obs["trial_weights"]):
                assert 0.0 <= y <= w <= 1.0 + 1e-12
                a[obs["parameter"]] += y
                b[obs["parameter"]] += w - y
            # the planning state's damage is the filter's MAP, the position is the physical one
            if r["status"] == "flying":
                assert (r["state"]["z1"], r["state"]["z2"]) == (
                    r["twin"]["filtered_map"]["z1"],
                    r["twin"]["filtered_map"]["z2"],
                )
        for p in mm.parameters:
            assert r["posteriors"][p]["alpha"] == pytest.approx(a[p], abs=1e-12)
            assert r["posteriors"][p]["beta"] == pytest.approx(b[p], abs=1e-12)


def test_noise_free_sensors_give_the_exact_mission(tmp_path):
    """With (almost) perfect sensors the expected counts are the true 0/1 trials: the sensed mission
    follows the exact-sensing mission step by step."""
    path = _scenario(tmp_path, "sigma = 0.001\nn_realisations = 5\n")
    s = load_scenario(path)
    mm = MissionModel(s, tmp_path / "work")
    for seed in (1, 2, 3):
        sensed_ = steps(fly(mm, s, tmp_path / f"s{seed}.jsonl", seed=seed))
        exact = steps(fly(mm, s, tmp_path / f"e{seed}.jsonl", seed=seed, sensing="exact"))
        assert [r["state"] for r in sensed_] == [r["state"] for r in exact]
        assert [r["decision"] for r in sensed_] == [r["decision"] for r in exact]
        for rs, re_ in zip(sensed_, exact):
            if rs["observation"]:
                n_exact = len(re_["observation"]["trials"])
                # the likelihood's smoothing (1e-3 spread over all estimates) keeps a rare advance's
                # posterior a little below 1 when q is small
                assert rs["observation"]["trials"][:n_exact] == pytest.approx(re_["observation"]["trials"], abs=0.02)
                assert rs["twin"]["truth"] == rs["twin"]["estimate"]


def test_sensed_mission_resumes_exactly(sensed, tmp_path):
    path, s, mm = sensed
    full = tmp_path / "full.jsonl"
    fly(mm, s, full, seed=17)
    lines = full.read_text().splitlines()
    settings_ = MonitorOptions(seed=17).resolve(s, mm.parameters)
    for k in range(1, len(lines)):
        log = tmp_path / f"cut{k}.jsonl"
        log.write_text("".join(x + "\n" for x in lines[:k]))
        Mission(mm, settings_, log).run(resume=True)
        assert [strip_volatile(json.loads(x)) for x in log.read_text().splitlines()] == [
            strip_volatile(json.loads(x)) for x in lines
        ]


def test_sensor_table_errors_name_the_line(tmp_path):
    path = _scenario(tmp_path, "n_realisations = 5\nsigma = -2\n")
    r = CliRunner().invoke(main, ["monitor", str(path), "--seed", "1", "--log", str(tmp_path / "l.jsonl")])
    assert r.exit_code == 2
    lines = path.read_text().splitlines()
    line = next(i for i, x in enumerate(lines, start=1) if x.startswith("sigma"))
    assert f"{path}:{line}: field 'sensors.sigma'" in r.output
    path = _scenario(tmp_path, "colour = 3\n")
    r = CliRunner().invoke(main, ["sensors", str(path)])
    assert r.exit_code == 2 and "colour" in r.output


def test_sensors_command_reports_the_accuracy(tmp_path):
    path = _scenario(
        tmp_path,
        "n_realisations = 30\n",
        failure_level=8,
        initial=(2, 2),
        width=3,
        height=3,
        targets=((2, 2),),
        no_fly=(),
    )
    r = CliRunner().invoke(main, ["sensors", str(path), "--json", "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output[r.output.index("{") :])
    assert 0.70 <= d["accuracy"] <= 0.80 and d["accuracy_z1"] >= 0.99  # the paper's 75.4 %, z1 100 %
    assert (tmp_path / "o" / "confusion.svg").stat().st_size > 0
    again = CliRunner().invoke(main, ["sensors", str(path), "--json"])
    assert json.loads(again.output[again.output.index("{") :])["source"] == "cache"


# ---------------------------------------------------------------------------------------------
# prediction


@settings(max_examples=6, deadline=None)
@given(qg=st.floats(0.01, 0.4), qa=st.floats(0.01, 0.6), p=st.floats(0.0, 1.0), horizon=st.integers(1, 6))
def test_network_prediction_equals_the_policys_damage_marginal(tmp_path_factory, qg, qa, p, horizon):
    """Where no wing can fail within the horizon, the paper's network with the chain's own policy
    pi_t(u | d) reproduces the induced chain's damage marginal exactly; numpy and pgmpy agree."""
    folder = tmp_path_factory.mktemp("pred")
    path = write_scenario(folder, **{**MISSION, "failure_level": 8, "initial": (0, 0)})
    s = load_scenario(path)
    belief = parse_belief([(0, 0, p), (0, 1, 1 - p)], s) if 0 < p < 1 else parse_belief(None, s)
    r = predict_mission(s, {"q_gen": qg, "q_agg": qa}, belief, horizon, folder / "w")
    m = np.array(r["marginals"])
    assert np.allclose(m.sum(axis=1), 1.0, atol=1e-12)
    assert r["max_network_difference"] < 1e-12
    lv = np.array(r["expected_level"])
    assert np.all(np.diff(lv, axis=0) >= -1e-12)  # damage never decreases in expectation
    qs = {c: (0.0 if c == "idle" else r["q"][c]) for c in r["classes"]}  # the policy's class order
    ref = twin.pgmpy_predict(m[0], qs, [np.array(pi) for pi in r["policy_by_step"]], horizon)
    assert np.abs(ref - np.array(r["network_marginals"])).max() < 1e-12


def test_predict_command_paper_setting(tmp_path):
    path = write_scenario(tmp_path, **{**MISSION, "failure_level": 8, "initial": (2, 2), "width": 4})
    out = tmp_path / "p"
    r = CliRunner().invoke(
        main,
        [
            "predict",
            str(path),
            "--belief",
            "0,0=0.75",
            "--belief",
            "0,1=0.25",
            "--q-gen",
            "0.02",
            "--q-agg",
            "0.10",
            "--horizon",
            "12",
            "--times",
            "0,6,12",
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.output
    d = json.loads((out / "prediction.json").read_text())
    assert d["selected"]["0"][0] == pytest.approx(0.75) and d["selected"]["0"][1] == pytest.approx(0.25)
    assert (out / "prediction.svg").stat().st_size > 0
    bad = CliRunner().invoke(main, ["predict", str(path), "--belief", "0,0=0.5", "--out", str(out)])
    assert bad.exit_code == 2 and "sum to" in bad.output


def test_prediction_in_a_run_folder_is_drawn_in_its_report(sensed, tmp_path):
    path, s, mm = sensed
    run = tmp_path / "run"
    r = CliRunner().invoke(main, ["monitor", str(path), "--seed", "2", "--log", str(run / "mission.jsonl")])
    assert r.exit_code in (0, 1, 5, 6), r.output  # core.outcomes: any mission outcome
    assert (run / "figures" / "state_evolution.svg").is_file() and (run / "figures" / "confusion.svg").is_file()
    r = CliRunner().invoke(main, ["predict", str(path), "--horizon", "6", "--times", "0,3,6", "--out", str(run)])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, ["report", str(run)])
    assert r.exit_code == 0, r.output
    html = (run / "report.html").read_text()
    assert 'src="figures/prediction.svg"' in html and 'src="figures/state_evolution.svg"' in html
