"""Learning state-dependent damage (issue 17): each observed step gives trials to the band the panel
was in before it; sensed steps split their expected counts by the filtered belief over levels;
every band's posterior follows its own trials, converges to its true value, and a band never
visited keeps its prior."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from tests.support import scenario_toml
from twinguard.generator import load_scenario
from twinguard.verifier.core.missionlog import strip_volatile
from twinguard.verifier.core.risk import Beta
from twinguard.verifier.monitor import Mission, MissionModel, MonitorOptions
from twinguard.verifier.monitor.learning import update
from twinguard.verifier.twin.network import expected_level_trials, expected_trials, state_index

BANDS = "bands = [[0, 1], [2, 3]]\nprior = [{ alpha = 2, beta = 20 }, { alpha = 2, beta = 10 }]\n"


def _write(folder: Path, gen: str, agg: str | None = None, extra: str = "", **kw) -> Path:
    kw = {"gentle": 5, "aggressive": 30, "true_agg": 0.15, **kw}  # gentle (the banded class) is cheaper
    text = scenario_toml(name="sd", failure_level=4, threshold=0.5, failure_cost=200, extra=extra, **kw)
    text = re.sub(r"\[parameters\.q_gen\]\n[^\[]*", f"[parameters.q_gen]\n{gen}\n\n", text, count=1)
    if agg:
        text = re.sub(r"\[parameters\.q_agg\]\n[^\[]*", f"[parameters.q_agg]\n{agg}\n\n", text, count=1)
    path = folder / "sd.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def banded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("banded")
    path = _write(
        folder,
        BANDS + "true = [0.05, 0.3]",
        "prior = { alpha = 2, beta = 8 }\ntrue = 0.2",
        width=4,
        height=4,
        targets=((3, 3),),
    )
    s = load_scenario(path)
    return s, MissionModel(s, folder / "work")


def fly(mm, s, log, **kw):
    Mission(mm, MonitorOptions(**kw).resolve(s, mm.parameters), log).run()
    return [json.loads(x) for x in log.read_text().splitlines()]


def _band(z: int) -> str:
    return "q_gen_b0" if z <= 1 else "q_gen_b1"


def test_trials_go_to_the_band_of_each_panel_before_the_step(banded):
    s, mm = banded
    mission = Mission(mm, MonitorOptions(seed=0).resolve(s, mm.parameters), Path("unused.jsonl"))
    truth = mm.truth({"q_gen_b0": 0.5, "q_gen_b1": 0.5, "q_agg": 0.5})
    rng = np.random.default_rng(3)
    seen = set()
    for z1 in range(4):
        for z2 in range(4):
            s0 = mm.built.state_index({"x": 1, "y": 0, "z1": z1, "z2": z2})
            choice = mm.choices(s0)["gentle_east"]
            for _ in range(4):
                s1 = mm.sample(truth, choice, rng)
                obs = mission._observation(s0, choice, s1, None)
                n = len(obs["trials"])
                # the band of each panel's level before the step, at every boundary (levels 1 | 2)
                assert obs["trial_parameters"] == [_band(z1), _band(z2)][:n]
                seen |= {(obs["trial_parameters"][0], obs["trials"][0])}
                after = update({p: Beta(1, 1) for p in mm.parameters}, obs)
                for p in mm.parameters:
                    k = [y for q, y in zip(obs["trial_parameters"], obs["trials"]) if q == p]
                    assert after[p] == Beta(1 + sum(k), 1 + len(k) - sum(k))
    assert {"q_gen_b0", "q_gen_b1"} <= {p for p, _ in seen}


def test_a_state_invariant_class_logs_no_band(banded):
    s, mm = banded
    mission = Mission(mm, MonitorOptions(seed=0).resolve(s, mm.parameters), Path("unused.jsonl"))
    s0 = mm.built.state_index({"x": 1, "y": 0, "z1": 1, "z2": 2})
    choice = mm.choices(s0)["aggressive_east"]
    s1 = mm.sample(mm.truth({"q_gen_b0": 0.1, "q_gen_b1": 0.1, "q_agg": 0.1}), choice, np.random.default_rng(0))
    obs = mission._observation(s0, choice, s1, None)
    assert "trial_parameters" not in obs and obs["parameter"] == "q_agg"


def _walk(mm, mission, true_q, steps, seed):
    """Many steps of the real model at ``true_q`` with random manoeuvres, each learnt from."""
    truth = mm.truth(true_q)
    rng = np.random.default_rng(seed)
    post = {p: Beta(1, 1) for p in mm.parameters}
    s = mm.init
    counts = dict.fromkeys(mm.parameters, 0.0)
    for _ in range(steps):
        names = sorted(mm.choices(s))
        choice = mm.choices(s)[names[rng.integers(len(names))]]
        s1 = mm.sample(truth, choice, rng)
        obs = mission._observation(s, choice, s1, None)
        for p in obs.get("trial_parameters", [obs["parameter"]] * len(obs["trials"])):
            counts[p] += 1
        post = update(post, obs)
        s = s1 if mm.status(s1) == "flying" else mm.init
    return post, counts


def test_band_posteriors_converge_to_the_true_band_values(tmp_path):
    # a long corridor with the target far away: panels run through every level many times
    path = _write(tmp_path, BANDS + "true = [0.08, 0.3]", width=6, height=1, targets=((5, 0),))
    s = load_scenario(path)
    mm = MissionModel(s, tmp_path / "work")
    mission = Mission(mm, MonitorOptions(seed=0).resolve(s, mm.parameters), tmp_path / "unused.jsonl")
    true_q = {"q_gen_b0": 0.08, "q_gen_b1": 0.3, "q_agg": 0.15}
    post, counts = _walk(mm, mission, true_q, 6000, seed=11)
    for p, q in true_q.items():
        d = post[p]
        mean, sd = d.a / (d.a + d.b), np.sqrt(d.a * d.b / ((d.a + d.b) ** 2 * (d.a + d.b + 1)))
        assert counts[p] > 300, counts
        assert abs(mean - q) < 4 * sd + 1e-3, (p, mean, q, sd, counts[p])


def test_growth_scale_is_learnt_from_trials_at_every_level(tmp_path):
    path = _write(
        tmp_path,
        "prior = { alpha = 2, beta = 20 }\ngrowth = [1, 1.5, 2, 3]\ntrue = 0.05",
        width=6,
        height=1,
        targets=((5, 0),),
    )
    s = load_scenario(path)
    mm = MissionModel(s, tmp_path / "work")
    mission = Mission(mm, MonitorOptions(seed=0).resolve(s, mm.parameters), tmp_path / "unused.jsonl")
    post, counts = _walk(mm, mission, {"q_gen": 0.05, "q_agg": 0.15}, 6000, seed=5)
    d = post["q_gen"]
    # Be(a + y, b + g (1 - y)) is exact in the successes, first order in q for the failures
    assert abs(d.a / (d.a + d.b) - 0.05) < 0.006, d
    assert counts["q_gen"] > 1000


def test_a_band_never_visited_keeps_its_prior(tmp_path):
    path = _write(
        tmp_path,
        BANDS + "true = [0.001, 0.5]",
        "prior = { alpha = 2, beta = 8 }\ntrue = 0.001",
        width=3,
        height=3,
        targets=((2, 2),),
    )
    s = load_scenario(path)
    mm = MissionModel(s, tmp_path / "work")
    (tmp_path / "run").mkdir()
    records = fly(mm, s, tmp_path / "run" / "mission.jsonl", seed=4)
    steps = [r for r in records if r["kind"] == "step"]
    trials = [p for r in steps if r["observation"] for p in r["observation"].get("trial_parameters", [])]
    assert trials and set(trials) == {"q_gen_b0"}, trials  # gentle flown, never from band 1
    summary = records[-1]
    assert summary["kind"] == "summary"
    assert (summary["posteriors"]["q_gen_b1"]["alpha"], summary["posteriors"]["q_gen_b1"]["beta"]) == (2.0, 10.0)
    assert records[0]["priors"]["q_gen_b1"] == {"alpha": 2.0, "beta": 10.0}
    assert records[0]["scenario_context"]["damage_laws"]["q_gen"]["bands"]["q_gen_b1"] == [2, 3]
    b0 = summary["posteriors"]["q_gen_b0"]
    assert b0["alpha"] + b0["beta"] == 22.0 + len(trials)  # band 0 learnt every trial
    # and the mission report says so: band 1 (and nothing else) learnt from no trial, kept its prior
    from twinguard.reports import render_run

    render_run(tmp_path / "run", html=False, md=True)
    rows = {
        line.split("|")[1].strip().replace("\\", ""): [c.strip() for c in line.split("|")[1:-1]]
        for line in (tmp_path / "run" / "report.md").read_text().splitlines()
        if line.startswith("| q")
    }
    noted = {name for name, cells in rows.items() if cells[-1] == "never observed: prior kept"}
    kept = {
        p
        for p, d in summary["posteriors"].items()
        if (d["alpha"], d["beta"]) == tuple(records[0]["priors"][p].values())
    }
    assert "q_gen_b1" in noted and "q_gen_b0" not in noted and noted == kept, rows
    assert float(rows["q_gen_b0"][3]) == len(trials) and float(rows["q_gen_b1"][3]) == 0.0, rows


def test_banded_mission_resumes_exactly_from_every_cut(banded, tmp_path):
    s, mm = banded
    full = tmp_path / "full.jsonl"
    records = fly(mm, s, full, seed=9)
    assert any("trial_parameters" in (r.get("observation") or {}) for r in records)
    lines = full.read_text().splitlines()
    settings_ = MonitorOptions(seed=9).resolve(s, mm.parameters)
    for k in range(1, len(lines), max(1, len(lines) // 5)):
        log = tmp_path / f"cut{k}.jsonl"
        log.write_text("".join(x + "\n" for x in lines[:k]))
        Mission(mm, settings_, log).run(resume=True)
        assert [strip_volatile(json.loads(x)) for x in log.read_text().splitlines()] == [
            strip_volatile(json.loads(x)) for x in lines
        ]


# -- expected counts from an uncertain state -----------------------------------------------------------
def _belief(levels, rng):
    b = rng.random(levels * levels)
    return b / b.sum()


def test_level_counts_with_one_rate_sum_to_the_state_invariant_counts():
    rng = np.random.default_rng(1)
    levels = 5
    C = rng.random((levels * levels, levels * levels)) + 0.1
    C /= C.sum(axis=0, keepdims=True)
    b = _belief(levels, rng)
    for o in range(0, levels * levels, 7):
        whole = expected_trials(b, "g", 0.2, C, o)
        split = expected_level_trials(b, [0.2] * (levels - 1), C, o)
        assert np.allclose(split.successes.sum(axis=1), whole.successes, atol=1e-12)
        assert np.allclose(split.trials.sum(axis=1), whole.trials, atol=1e-12)
        assert np.allclose(split.posterior, whole.posterior, atol=1e-12)


def test_level_counts_with_exact_observations_are_the_true_trials_at_the_true_levels():
    levels = 5
    C = np.eye(levels * levels)
    b = np.zeros(levels * levels)
    b[state_index(1, 2, levels)] = 1.0
    rates = [0.1, 0.2, 0.3, 0.4]
    # panel 1 advanced 1 -> 2, panel 2 stayed at 2
    lt = expected_level_trials(b, rates, C, state_index(2, 2, levels))
    assert lt.trials[0].tolist() == [0, 1, 0, 0] and lt.trials[1].tolist() == [0, 0, 1, 0]
    assert lt.successes[0].tolist() == [0, 1, 0, 0] and lt.successes[1].tolist() == [0, 0, 0, 0]


def test_sensed_banded_mission_splits_counts_by_band_and_resumes(tmp_path, monkeypatch):
    monkeypatch.setenv("TWINGUARD_CACHE", str(tmp_path / "cache"))
    path = _write(
        tmp_path,
        BANDS + "true = [0.2, 0.4]",
        "prior = { alpha = 2, beta = 8 }\ntrue = 0.3",
        width=4,
        height=4,
        targets=((3, 3),),
        extra='[monitor]\nsensing = "strain"\n[sensors]\nn_realisations = 30\n',
    )
    s = load_scenario(path)
    mm = MissionModel(s, tmp_path / "work")
    log = tmp_path / "log.jsonl"
    records = fly(mm, s, log, seed=2)
    a = {p: s.parameters[p].prior.alpha for p in mm.parameters}
    b = {p: s.parameters[p].prior.beta for p in mm.parameters}
    split = False
    for r in (r for r in records if r["kind"] == "step"):
        obs = r["observation"]
        if obs:
            params = obs.get("trial_parameters", [obs["parameter"]] * len(obs["trials"]))
            split |= len(params) > 2
            for p, y, w in zip(params, obs["trials"], obs["trial_weights"]):
                assert 0.0 <= y <= w <= 1.0 + 1e-12
                a[p] += y
                b[p] += w - y
        for p in mm.parameters:
            assert r["posteriors"][p]["alpha"] == pytest.approx(a[p], abs=1e-12)
            assert r["posteriors"][p]["beta"] == pytest.approx(b[p], abs=1e-12)
    assert split, "no sensed step was uncertain about a panel's band"
    again = tmp_path / "again.jsonl"
    lines = log.read_text().splitlines()
    again.write_text("".join(x + "\n" for x in lines[: len(lines) // 2]))
    Mission(mm, MonitorOptions(seed=2).resolve(s, mm.parameters), again).run(resume=True)
    assert [strip_volatile(json.loads(x)) for x in again.read_text().splitlines()] == [
        strip_volatile(json.loads(x)) for x in lines
    ]


# -- a banded asset flown with the paper's state-invariant model (true_bands) ------------------------
def test_an_invariant_model_flies_a_banded_asset(tmp_path):
    path = _write(
        tmp_path,
        "prior = { alpha = 2, beta = 20 }\ntrue_bands = [[0, 1], [2, 3]]\ntrue = [0.05, 0.6]",
        width=6,
        height=1,
        targets=((5, 0),),
    )
    s = load_scenario(path)
    mm = MissionModel(s, tmp_path / "work")
    assert mm.parameters == ["q_gen", "q_agg"]  # the planner's model has one q per class
    truth = mm.truth(s.true_values())
    rng = np.random.default_rng(0)
    moved = {0: [], 1: []}
    for z in range(4):
        s0 = mm.built.state_index({"x": 2, "y": 0, "z1": z, "z2": 0})
        choice = mm.choices(s0)["gentle_east"]
        for _ in range(300):
            s1 = mm.sample(truth, choice, rng)
            moved[z >= 2].append(int(mm.table[s1, mm.z[0]]) - z)
    # the asset advances a panel with its band's probability, not the model's single q
    assert abs(np.mean(moved[0]) - 0.05) < 0.03 and abs(np.mean(moved[1]) - 0.6) < 0.06, (
        np.mean(moved[0]),
        np.mean(moved[1]),
    )


def test_true_bands_need_one_value_per_band(tmp_path):
    from twinguard.verifier.core.errors import ScenarioError

    path = _write(tmp_path, "prior = { alpha = 2, beta = 20 }\ntrue_bands = [[0, 1], [2, 3]]\ntrue = 0.05")
    with pytest.raises(ScenarioError) as e:
        load_scenario(path)
    assert e.value.field == "parameters.q_gen.true" and "one value per band" in e.value.message
