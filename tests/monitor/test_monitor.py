"""The monitor loop: conjugate updates, incremental = from-scratch re-verification, exact resume
after SIGKILL, observation streams with line-numbered errors, alerts, campaigns."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.support import valid, write_scenario
from twinguard.generator import load_scenario
from twinguard.verifier.cli import main
from twinguard.verifier.core.missionlog import read_log, strip_volatile
from twinguard.verifier.core.outcomes import campaign_exit_code, mission_exit_code
from twinguard.verifier.core.risk import Beta
from twinguard.verifier.monitor import Mission, MissionModel, MissionSettings, MonitorOptions

ROOT = Path(__file__).resolve().parents[2]

# a 4x4 mission with one no-fly cell and damage that shows within a few steps
MISSION = dict(
    name="mission",
    width=4,
    height=4,
    targets=((3, 3),),
    no_fly=((1, 1),),
    initial=(0, 0),
    failure_level=3,
    prior_gen=(2, 20),
    prior_agg=(2, 8),
    threshold=0.5,
    true_gen=0.15,
    true_agg=0.35,
    failure_cost=200,
)


@pytest.fixture(scope="module")
def mission_model(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mission")
    path = write_scenario(folder, **MISSION)
    s = load_scenario(path)
    return path, s, MissionModel(s, folder / "work")


def fly(mm, s, log: Path, **kw) -> list[dict]:
    settings_ = MonitorOptions(**kw).resolve(s, mm.parameters)
    Mission(mm, settings_, log).run()
    valid(log)  # the log writer's records follow the mission-log schema
    for policy in log.parent.glob("policy_*.json"):
        valid(policy)
    return [json.loads(line) for line in log.read_text().splitlines()]


def steps_of(records):
    return [r for r in records if r["kind"] == "step"]


# ---------------------------------------------------------------------------------------------
# posteriors


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    seed=st.integers(0, 10_000),
    estimator=st.sampled_from(["cvar", "map", "worst", "mean"]),
    qg=st.floats(0.05, 0.6),
    qa=st.floats(0.05, 0.6),
)
def test_posterior_is_the_batch_conjugate_update(mission_model, tmp_path_factory, seed, estimator, qg, qa):
    _, s, mm = mission_model
    log = tmp_path_factory.mktemp("post") / "log.jsonl"
    records = fly(mm, s, log, seed=seed, estimator=estimator, true_q={"q_gen": qg, "q_agg": qa})
    prior = {p: Beta(s.parameters[p].prior.alpha, s.parameters[p].prior.beta) for p in mm.parameters}
    k = {p: 0 for p in mm.parameters}
    n = {p: 0 for p in mm.parameters}
    for r in steps_of(records):
        obs = r["observation"]
        if obs:
            k[obs["parameter"]] += sum(obs["trials"])
            n[obs["parameter"]] += len(obs["trials"])
        for p in mm.parameters:
            batch = prior[p].update_many(k[p], n[p])
            assert r["posteriors"][p] == batch.as_dict()
    # every level a panel gained is one success, and nothing else is
    first, last = steps_of(records)[0]["state"], steps_of(records)[-1]["state"]
    assert sum(k.values()) == (last["z1"] - first["z1"]) + (last["z2"] - first["z2"])


def test_trials_follow_the_model_sub_steps(mission_model, tmp_path):
    """Panel 1 is always tried; panel 2 is not when the step crashed before its sub-step."""
    _, s, mm = mission_model
    seen_crash = False
    for seed in range(40):
        records = fly(mm, s, tmp_path / f"l{seed}.jsonl", seed=seed, true_q={"q_gen": 0.5, "q_agg": 0.6})
        for r in steps_of(records):
            obs = r["observation"]
            if not obs:
                continue
            crashed_early = r["status"] == "crash" and obs["to"]["z2"] == obs["from"]["z2"]
            assert len(obs["trials"]) == (1 if crashed_early else 2)
            seen_crash |= crashed_early
    assert seen_crash


# ---------------------------------------------------------------------------------------------
# incremental = from scratch


def _fresh_verify(path, folder, estimator, r):
    """``twinguard verify`` from scratch at a logged step: its state and posteriors."""
    post = ",".join(f"{p}={d['alpha']!r}:{d['beta']!r}" for p, d in r["posteriors"].items())
    state = ",".join(f"{k}={v}" for k, v in r["state"].items())
    res = CliRunner().invoke(
        main,
        [
            "verify",
            str(path),
            "--estimator",
            estimator,
            "--posterior",
            post,
            "--from-state",
            state,
            "--out",
            str(folder / "v"),
            "--json",
            "--no-html",
        ],
    )
    assert res.exit_code in (0, 1, 3), res.output
    report = valid(json.loads(res.stdout))
    for p, e in report["estimates"].items():
        assert e["value"] == r["estimates"][p]
    assert report["from_state"] == r["state"]
    return report


@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 10_000), estimator=st.sampled_from(["cvar", "map", "worst"]), pick=st.integers(0, 100))
def test_the_storm_planner_equals_a_fresh_verify(mission_model, tmp_path_factory, seed, estimator, pick):
    """planner storm: every step is the full Storm re-verification, the same as verify from scratch."""
    path, s, mm = mission_model
    folder = tmp_path_factory.mktemp("fresh")
    records = [
        r
        for r in steps_of(fly(mm, s, folder / "log.jsonl", seed=seed, estimator=estimator, planner="storm"))
        if r["plan"]
    ]
    r = records[pick % len(records)]
    report, plan = _fresh_verify(path, folder, estimator, r), r["plan"]
    assert plan["route"] == "storm"
    for key, ours in (
        ("max_safety", "max_safety"),
        ("min_cost", "min_cost"),
        ("scheduler_safety", "min_cost_scheduler_safety"),
    ):
        for side in ("value", "lower", "upper"):
            assert report["results"][key][side] == pytest.approx(plan[ours][side], rel=1e-12, abs=1e-12)
    assert report["verdict"] == plan["verdict"]
    if plan["policy"] != "min_cost":  # the fallback flies the safest scheduler: the best achievable safety
        assert plan["safety"]["value"] == pytest.approx(report["results"]["max_safety"]["value"], abs=1e-6)


def _flown_policy(mm, log: Path, t: int):
    """The rows of the policy the step at t flew, recomputed: the mission's plans are planned again
    in order up to that step, as a resumed mission plans them (each certified solve starts from
    the one before), and the step's record is checked to come out the same."""
    header, steps, _, _ = read_log(log)
    k = next(k for k, r in enumerate(steps) if r["t"] == t)
    plan = Mission(mm, MissionSettings.from_dict(header["settings"]), log)._replan(steps, k)
    return plan.rows


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    seed=st.integers(0, 10_000),
    estimator=st.sampled_from(["cvar", "map", "worst"]),
    pick=st.integers(0, 100),
    fast=st.booleans(),
)
def test_every_engine_decision_holds_against_a_fresh_verify(
    mission_model, tmp_path_factory, seed, estimator, pick, fast
):
    """The engine's guarantees, re-checked from scratch at a logged step: the flown policy's safety and
    cost (an independent scipy solve on Storm's instantiated model) lie in the logged bounds, its
    safety reaches p when the record says holds, its cost is within the logged gap of the minimum
    that verify computes, and the logged bounds of the optimum contain verify's."""
    from twinguard.verifier import storm
    from twinguard.verifier.planning import solve

    path, s, mm = mission_model
    folder = tmp_path_factory.mktemp("engine")
    records = [
        r
        for r in steps_of(
            fly(mm, s, folder / "log.jsonl", seed=seed, estimator=estimator, fast_path=fast, gap=0.05 if fast else 0.0)
        )
        if r["plan"]
    ]
    i = pick % len(records)
    r, plan = records[i], records[i]["plan"]
    assert plan["route"] in (("full", "pipelined") if fast and i > 0 else ("full",))
    report = _fresh_verify(path, folder, estimator, r)
    rows = _flown_policy(mm, folder / "log.jsonl", r["t"])
    assert (
        rows[mm.built.state_index(r["state"])] == mm.choices(mm.built.state_index(r["state"]))[r["decision"]["action"]]
    )
    arrays = storm.export_arrays(
        mm.built.instantiate(r["estimates"]), rewards=("cost",), labels=("goal", "crash", "done")
    )
    P, at = arrays.matrix[rows].tocsr(), mm.built.state_index(r["state"])
    safety = solve.reach_probability(P, arrays.labels["goal"], arrays.labels["crash"])[at]
    done = arrays.labels["done"] | arrays.labels["goal"] | arrays.labels["crash"]
    cost = solve.expected_reward(P, arrays.rewards["cost"][rows] * ~done, done)[at]
    assert plan["safety"]["lower"] - 1e-12 <= safety <= plan["safety"]["upper"] + 1e-12
    assert (
        plan["expected_cost_to_go"]["lower"] * (1 - 1e-12) <= cost <= plan["expected_cost_to_go"]["upper"] * (1 + 1e-12)
    )
    if plan["verdict"] == "holds":
        assert safety >= plan["threshold"]
    optimum = report["results"]["min_cost"]
    assert cost <= (1 + plan["gap"]) * optimum["upper"] * (1 + 1e-9) and cost >= optimum["lower"] * (1 - 1e-9)
    assert plan["min_cost"]["lower"] <= optimum["upper"] and optimum["lower"] <= plan["min_cost"]["upper"]
    assert plan["max_safety"]["lower"] <= report["results"]["max_safety"]["upper"]


def test_without_gap_or_fast_path_the_missions_are_the_same(mission_model, tmp_path):
    _, s, mm = mission_model
    for seed in (1, 2, 3):
        off = fly(mm, s, tmp_path / f"off{seed}.jsonl", seed=seed, fast_path=False)
        zero = fly(mm, s, tmp_path / f"zero{seed}.jsonl", seed=seed, gap=0.0)
        on = fly(mm, s, tmp_path / f"on{seed}.jsonl", seed=seed)
        strip = lambda recs: [{k: v for k, v in strip_volatile(r).items() if k != "settings"} for r in recs[1:]]
        assert strip(off) == strip(zero)
        assert {st["plan"]["route"] for st in steps_of(off) if st["plan"]} == {"full"}
        # the fast path flies the policy of the step before once it is certified safe: the same
        # actions, here, with the solution at the new estimate computed after the decision
        assert [st["decision"] for st in steps_of(on)] == [st["decision"] for st in steps_of(off)]


def test_initial_expected_cost_is_verify_under_the_prior(mission_model, tmp_path):
    path, s, mm = mission_model
    records = fly(mm, s, tmp_path / "log.jsonl", seed=3)
    summary = records[-1]
    res = CliRunner().invoke(main, ["verify", str(path), "--out", str(tmp_path / "v"), "--json"])
    report = json.loads(res.output[res.output.index("{") :])
    assert summary["initial_expected_cost"] == pytest.approx(report["results"]["scheduler_cost"]["value"], rel=1e-12)
    observed = [r["observation"]["cost"] for r in steps_of(records) if r["observation"]]
    assert summary["actual_cost"] == pytest.approx(sum(observed))
    e0 = summary["initial_expected_cost"]
    assert summary["cost_reduction_percent"] == pytest.approx(100 * (e0 - summary["actual_cost"]) / e0)
    assert summary["outcome"] in ("goal", "crash")
    assert summary["steps"] == len(observed)


# ---------------------------------------------------------------------------------------------
# resume


def _compare(a_lines: list[str], b_lines: list[str]) -> None:
    a = [strip_volatile(json.loads(x)) for x in a_lines]
    b = [strip_volatile(json.loads(x)) for x in b_lines]
    assert a == b


@pytest.mark.parametrize("seed", [1, 5])
def test_resume_from_every_prefix_reproduces_the_log(mission_model, tmp_path, seed):
    _, s, mm = mission_model
    full = tmp_path / "full.jsonl"
    fly(mm, s, full, seed=seed)
    lines = full.read_text().splitlines()
    settings_ = MonitorOptions(seed=seed).resolve(s, mm.parameters)
    for k in range(1, len(lines)):
        for torn in (False, True):
            log = tmp_path / f"cut{k}{torn}.jsonl"
            text = "".join(x + "\n" for x in lines[:k])
            if torn:  # a write cut short by the kill
                text += lines[k][: len(lines[k]) // 2]
            log.write_text(text)
            m = Mission(mm, settings_, log)
            m.run(resume=True)
            _compare(lines, log.read_text().splitlines())
            assert torn == any("incomplete last line" in n for n in m.notes)


def _wait_for_lines(path: Path, n: int, proc, timeout=120.0) -> None:
    t0 = time.time()
    while time.time() - t0 < timeout:
        if path.exists() and path.read_bytes().count(b"\n") >= n:
            return
        if proc.poll() is not None:
            return
        time.sleep(0.002)


def test_sigkill_and_resume_gives_the_uninterrupted_log(tmp_path):
    """A real process, killed with SIGKILL mid-mission (after 2 lines of its log), resumed, the
    resumed process killed too (after 5 lines), resumed again: the log an uninterrupted run writes."""
    scen = write_scenario(
        tmp_path,
        **{
            **MISSION,
            "name": "longer",
            "width": 6,
            "height": 6,
            "targets": ((5, 0), (5, 5)),
            "failure_level": 6,
            "true_gen": 0.1,
            "true_agg": 0.2,
        },
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "twinguard", "monitor", str(scen), "--seed", "11"]
    ref = tmp_path / "ref.jsonl"
    subprocess.run(cmd + ["--log", str(ref)], env=env, capture_output=True, check=False, timeout=300)
    n_ref = len(ref.read_text().splitlines())
    killed = tmp_path / "killed.jsonl"
    for kill_after, args in ((2, ["--log", str(killed)]), (5, ["--log", str(killed), "--resume"])):
        proc = subprocess.Popen(cmd + args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        _wait_for_lines(killed, kill_after, proc)
        was_running = proc.poll() is None
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert was_running, f"the mission ended before it could be killed after {kill_after} lines; make it longer"
        assert killed.read_bytes().count(b"\n") < n_ref
    res = subprocess.run(
        [sys.executable, "-m", "twinguard", "monitor", str(scen), "--log", str(killed), "--resume"],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode in (0, 1, 5, 6), res.stderr
    _compare(ref.read_text().splitlines(), killed.read_text().splitlines())


def test_resume_refuses_other_options_or_scenario(mission_model, tmp_path):
    path, s, mm = mission_model
    log = tmp_path / "log.jsonl"
    fly(mm, s, log, seed=2)
    lines = log.read_text().splitlines()
    log.write_text("\n".join(lines[:3]) + "\n")
    r = CliRunner().invoke(main, ["monitor", str(path), "--log", str(log), "--resume", "--estimator", "map"])
    assert r.exit_code == 2 and "estimator" in r.output and f"{log}:1" in r.output
    other = write_scenario(tmp_path, **{**MISSION, "failure_cost": 300})
    r = CliRunner().invoke(main, ["monitor", str(other), "--log", str(log), "--resume"])
    assert r.exit_code == 2 and "scenario file changed" in r.output
    r = CliRunner().invoke(main, ["monitor", str(path), "--log", str(log), "--seed", "2"])
    assert r.exit_code == 2 and "--resume" in r.output  # never overwrite a log
    assert log.read_text().splitlines() == lines[:3]


# ---------------------------------------------------------------------------------------------
# observation streams


def _stream_lines(records) -> list[str]:
    return [
        json.dumps({"action": r["observation"]["action"], "next": r["observation"]["to"]})
        for r in steps_of(records)
        if r["observation"]
    ]


def test_a_stream_of_the_simulated_transitions_gives_the_same_mission(mission_model, tmp_path):
    path, s, mm = mission_model
    records = fly(mm, s, tmp_path / "sim.jsonl", seed=9)
    stream = tmp_path / "obs.jsonl"
    stream.write_text("\n".join(_stream_lines(records)) + "\n")
    r = CliRunner().invoke(
        main, ["monitor", str(path), "--observations", str(stream), "--log", str(tmp_path / "live.jsonl")]
    )
    assert r.exit_code in (0, 1, 5, 6), r.output  # core.outcomes: any mission outcome
    live = [json.loads(x) for x in (tmp_path / "live.jsonl").read_text().splitlines()]
    assert strip_volatile(steps_of(live)) == strip_volatile(steps_of(records))


CORRUPTIONS = {
    "not json": lambda line: line[:-3],
    "unknown action": lambda line: line.replace('"action": "', '"action": "loop_'),
    "impossible outcome": lambda line: line.replace('"x": ', '"x": 1'),
    "missing next": lambda line: json.dumps({"action": json.loads(line)["action"]}),
    "unknown key": lambda line: line[:-1] + ', "extra": 1}',
}


def _check_a_malformed_line(path, records, folder: Path, which: int, kind: str) -> None:
    """Corrupt line ``which`` (taken modulo the stream's length) of the stream of ``records``' mission:
    the monitor names the file and line, logs every step before it as the simulation did, and
    resumes to the full mission once the stream is fixed."""
    lines = _stream_lines(records)
    n = which % len(lines)  # 0-based index of the bad line
    bad = list(lines)
    bad[n] = CORRUPTIONS[kind](bad[n])
    stream = folder / "obs.jsonl"
    stream.write_text("\n".join(bad) + "\n")
    log = folder / "live.jsonl"
    r = CliRunner().invoke(main, ["monitor", str(path), "--observations", str(stream), "--log", str(log)])
    assert r.exit_code == 2, r.output
    assert f"{stream}:{n + 1}:" in r.output
    assert "Traceback" not in r.output
    live = [json.loads(x) for x in log.read_text().splitlines()]
    # the header and the steps before the bad line are all there, as the simulation logged them
    assert strip_volatile(steps_of(live)) == strip_volatile(steps_of(records)[: n + 1])
    # fixed, the stream resumes to the full mission
    stream.write_text("\n".join(lines) + "\n")
    r = CliRunner().invoke(main, ["monitor", str(path), "--observations", str(stream), "--log", str(log), "--resume"])
    assert r.exit_code in (0, 1, 5, 6), r.output  # core.outcomes: any mission outcome
    live = [json.loads(x) for x in log.read_text().splitlines()]
    assert strip_volatile(steps_of(live)) == strip_volatile(steps_of(records))


@pytest.fixture(scope="module")
def simulated(mission_model, tmp_path_factory):
    """One simulated mission (seed 1: six steps, the last a crash) whose transitions the stream tests corrupt."""
    path, s, mm = mission_model
    return fly(mm, s, tmp_path_factory.mktemp("simulated") / "sim.jsonl", seed=1)


# each kind of corruption once, on the first, second, a middle, the next-to-last and the last line
@pytest.mark.parametrize("kind, which", list(zip(sorted(CORRUPTIONS), [0, 1, None, -2, -1])))
def test_a_malformed_stream_line_is_named_and_nothing_logged_is_lost(mission_model, simulated, tmp_path, kind, which):
    path, _, _ = mission_model
    length = len(_stream_lines(simulated))
    assert length >= 5, "the simulated mission is too short to corrupt five different lines"
    _check_a_malformed_line(path, simulated, tmp_path, length // 2 if which is None else which, kind)


@pytest.mark.slow
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 1000), which=st.integers(0, 100), kind=st.sampled_from(sorted(CORRUPTIONS)))
def test_malformed_stream_lines_are_named_and_nothing_logged_is_lost(
    mission_model, tmp_path_factory, seed, which, kind
):
    """The same on random missions, lines and corruptions (the default run checks each corruption once)."""
    path, s, mm = mission_model
    folder = tmp_path_factory.mktemp("stream")
    _check_a_malformed_line(path, fly(mm, s, folder / "sim.jsonl", seed=seed), folder, which, kind)


def test_a_stream_may_pause_and_resume(mission_model, tmp_path):
    path, s, mm = mission_model
    records = fly(mm, s, tmp_path / "sim.jsonl", seed=4)
    lines = _stream_lines(records)
    first = tmp_path / "part.jsonl"
    first.write_text("\n".join(lines[:2]) + "\n")
    log = tmp_path / "live.jsonl"
    r = CliRunner().invoke(main, ["monitor", str(path), "--observations", str(first), "--log", str(log)])
    alerted = any(json.loads(x).get("alert") for x in log.read_text().splitlines()[1:])
    assert r.exit_code == (5 if alerted else 6) and "paused after 2 observations" in r.output  # unfinished
    first.write_text("\n".join(lines) + "\n")
    r = CliRunner().invoke(main, ["monitor", str(path), "--log", str(log), "--resume"])
    assert r.exit_code in (0, 1, 5, 6), r.output  # core.outcomes: any mission outcome
    live = [json.loads(x) for x in log.read_text().splitlines()]
    assert strip_volatile(steps_of(live)) == strip_volatile(steps_of(records))


# ---------------------------------------------------------------------------------------------
# alerts, modes, campaigns, scenario files


def test_no_safe_scheduler_raises_an_alert_and_flies_the_safest(mission_model, tmp_path):
    path, s, mm = mission_model
    log = tmp_path / "log.jsonl"
    r = CliRunner().invoke(main, ["monitor", str(path), "--seed", "1", "--threshold", "1", "--log", str(log)])
    outcome = [json.loads(x) for x in log.read_text().splitlines()][-1]["outcome"]
    assert r.exit_code == (1 if outcome == "crash" else 5)  # a crash, or alerts without one
    assert "ALERT t=0" in r.output
    planned = [x for x in steps_of([json.loads(line) for line in log.read_text().splitlines()]) if x["plan"]]
    assert planned[0]["alert"]["kind"] == "no_safe_scheduler"
    for rec in planned:
        p = rec["plan"]
        if p["max_safety"]["upper"] < 1:
            assert rec["alert"]["kind"] == "no_safe_scheduler"
            assert rec["decision"]["policy"] == "max_safety"
            assert p["safety"]["upper"] >= p["max_safety"]["lower"] - 1e-9  # the safest scheduler attains Pmax
        else:  # near the goal, no damage can fail the wing any more: safety 1 holds
            assert rec["alert"] is None and p["verdict"] == "holds"


def _constrained_optimum(mm, r, p: float):
    """The constrained solver from scratch at a logged step: its state, its estimates."""
    from twinguard.verifier import storm
    from twinguard.verifier.planning import Solver

    mdp = mm.built.instantiate(r["estimates"])
    storm.with_initial_state(mdp, mm.built.state_index(r["state"]))
    a = mm.checker.analyse(mdp, p, stopping=mm.stopping)
    res = Solver(mdp, mm.built.program, mm.spec, mm.precision).solve(p, pmax=a.max_safety, front=False)
    return res


@pytest.mark.parametrize("planner", ["engine", "storm"])
def test_constrained_monitor_meets_the_threshold_at_every_step(mission_model, tmp_path, planner):
    """Every step that says holds flies a policy whose safety is proven >= p; on the engine, a step
    that flies the min-cost policy (the threshold does not bind) flies the constrained optimum within
    its logged gap, as the constrained solver run from scratch at the logged state and estimates
    confirms; an infeasible step is one where the solver finds no policy meeting p."""
    path, s, mm = mission_model
    records = fly(mm, s, tmp_path / "log.jsonl", seed=6, mode="constrained", threshold=0.6, planner=planner)
    planned = [r for r in steps_of(records) if r["plan"]]
    assert planned
    rechecked = 0
    for r in planned:
        p = r["plan"]
        if p["verdict"] == "holds":
            assert p["safety"]["lower"] >= 0.6
            # the engine's fast path flies the previous estimate's policy: its gap is logged
            slack = p["gap"] if p["route"] == "pipelined" else 0.0
            assert (
                p["expected_cost_to_go"]["value"] <= p["min_cost"]["upper"] * (1 + slack) + 1e-6
                or p["min_cost_scheduler_safety"]["upper"] < 0.6
            )
        if planner == "storm" or p["route"] == "storm":
            assert p["policy"] in ("constrained", "max_safety") and "constrained_cost" in p
            if p["verdict"] == "holds":
                assert p["policy"] == "constrained"
        elif rechecked < 4:
            rechecked += 1
            res = _constrained_optimum(mm, r, 0.6)
            if p["constrained"] == "min-cost policy meets p":
                assert p["policy"] == "min_cost" and p["verdict"] == "holds"
                flown, best = p["expected_cost_to_go"], res.optimal.cost
                assert flown["upper"] >= best * (1 - 1e-6) - 1e-9  # feasible: not below the optimum
                assert flown["value"] <= best * (1 + max(p["gap"], 1e-6)) + 1e-6  # within its logged gap
            else:
                assert p["constrained"] == "infeasible" and p["policy"] == "max_safety"
                assert not res.feasible
        dist = r["decision"].get("distribution", {r["decision"]["action"]: 1.0})
        assert dist[r["decision"]["action"]] > 0
    assert planner == "storm" or rechecked > 0


def test_campaign_aggregates_its_missions_and_resumes(mission_model, tmp_path):
    path, s, mm = mission_model
    out = tmp_path / "camp"
    # in this process (--workers 0): a campaign's missions are the same on any cluster
    # (tests/campaign), what is checked here is the aggregation and the resume
    args = ["campaign", str(path), "--runs", "4", "--seed", "10", "--workers", "0", "--out", str(out)]
    r = CliRunner().invoke(main, args)
    c = valid(out / "campaign.json")
    codes = [mission_exit_code(m["outcome"], m["alerts"]) for m in c["missions"]]
    assert r.exit_code == campaign_exit_code(codes), r.output  # the most serious mission's code
    red = [m["cost_reduction_percent"] for m in c["missions"]]
    assert c["cost_reduction_percent"]["mean"] == pytest.approx(sum(red) / 4)
    lo, hi = c["cost_reduction_percent"]["ci95"]
    assert lo <= c["cost_reduction_percent"]["mean"] <= hi
    assert c["crash_rate"]["k"] == sum(m["outcome"] == "crash" for m in c["missions"])
    assert sorted(p.name for p in out.glob("mission-seed*.jsonl")) == [f"mission-seed{i}.jsonl" for i in range(10, 14)]
    before = {p.name: p.read_text() for p in out.glob("*.jsonl")}
    r = CliRunner().invoke(main, args)
    assert r.exit_code == campaign_exit_code(codes)
    assert {p.name: p.read_text() for p in out.glob("*.jsonl")} == before  # read back, not re-flown
    assert json.loads((out / "campaign.json").read_text())["missions"] == c["missions"]


def test_paper_scenarios_carry_the_papers_settings():
    cvar = load_scenario(ROOT / "models" / "paper_cvar.toml")
    mapc = load_scenario(ROOT / "models" / "paper_map.toml")
    for s, priors, true, est in (
        (cvar, ((2, 66), (2, 20)), (0.03, 0.10), "cvar"),
        (mapc, ((2, 14), (2, 5)), (0.02, 0.10), "map"),
    ):
        assert (s.parameters["q_gen"].prior.alpha, s.parameters["q_gen"].prior.beta) == priors[0]
        assert (s.parameters["q_agg"].prior.alpha, s.parameters["q_agg"].prior.beta) == priors[1]
        assert s.true_values() == {"q_gen": true[0], "q_agg": true[1]}
        assert s.verify.estimator == est and s.verify.alpha == 0.25
        assert s.damage.initial == (2, 2)
        assert s.spec["shortest_mission"] == 40


@pytest.mark.parametrize(
    "body, field",
    [
        ("[monitor]\nsteps = 0\n", "monitor.steps"),
        ("[monitor]\nmode = \"fast\"\n", "monitor.mode"),
        ("[monitor]\nspeed = 3\n", "monitor.speed"),
        ("[monitor]\nseed = -1\n", "monitor.seed"),
    ],
)
def test_monitor_section_errors_name_the_field(tmp_path, body, field):
    p = write_scenario(tmp_path, **{**MISSION, "extra": body})
    r = CliRunner().invoke(main, ["monitor", str(p), "--seed", "1", "--log", str(tmp_path / "l.jsonl")])
    assert r.exit_code == 2
    assert f"field '{field}'" in r.output and f"{p}:" in r.output


def test_simulation_without_true_values_is_refused_and_without_a_seed_takes_the_default(tmp_path):
    p = write_scenario(tmp_path, **{**MISSION, "true_gen": None})
    r = CliRunner().invoke(main, ["monitor", str(p), "--seed", "1", "--log", str(tmp_path / "l.jsonl")])
    assert r.exit_code == 2 and "--true-q-gen" in r.output
    # without --seed a simulation flies with the default seed, and says so (issue 14, item 1)
    p = write_scenario(tmp_path, **MISSION)
    r = CliRunner().invoke(main, ["monitor", str(p), "--log", str(tmp_path / "m.jsonl"), "--steps", "2"])
    assert r.exit_code in (0, 1, 5, 6) and "seed 0" in r.output
    header = json.loads((tmp_path / "m.jsonl").read_text().splitlines()[0])
    assert header["settings"]["seed"] == 0


def test_corrupt_log_line_is_named(mission_model, tmp_path):
    path, s, mm = mission_model
    log = tmp_path / "log.jsonl"
    fly(mm, s, log, seed=2)
    lines = log.read_text().splitlines()
    lines[2] = lines[2][:10]
    log.write_text("\n".join(lines) + "\n")
    r = CliRunner().invoke(main, ["monitor", str(path), "--log", str(log), "--resume"])
    assert r.exit_code == 2 and f"{log}:3:" in r.output
    with pytest.raises(Exception):
        read_log(log)


def test_expected_cost_split_matches_an_independent_evaluation(mission_model, tmp_path):
    """The summary's manoeuvre part of the initial expected cost equals the expected manoeuvre cost
    of the t = 0 scheduler, recomputed with scipy on its induced chain from the scenario's costs."""
    import numpy as np

    from twinguard.verifier import storm
    from twinguard.verifier.monitor import estimates_of, priors_of
    from twinguard.verifier.planning import solve

    _, s, mm = mission_model
    records = fly(mm, s, tmp_path / "log.jsonl", seed=8)
    summary = records[-1]
    settings_ = MonitorOptions(seed=8).resolve(s, mm.parameters)
    mdp = mm.built.instantiate(estimates_of(priors_of(s, mm.parameters), settings_))
    a = mm.checker.analyse(mdp, settings_.threshold)
    ex = storm.export_arrays(a.induced, labels=("done",))
    cost = {m.name: m.cost for m in s.manoeuvres}
    r = np.array(
        [
            next((c for n, c in cost.items() if (ex.action_of(i) or "").startswith(n + "_")), 0.0)
            for i in range(ex.matrix.shape[0])
        ]
    )
    init = int(np.flatnonzero(ex.initial)[0])
    manoeuvres = solve.expected_reward(ex.matrix, r, ex.labels["done"])[init]
    split = summary["initial_cost_split"]
    assert split["expected_manoeuvre_cost"] == pytest.approx(manoeuvres, rel=1e-6)
    assert split["expected_failure_cost"] + split["expected_manoeuvre_cost"] == pytest.approx(
        summary["initial_expected_cost"]
    )


def test_stdin_stream_errors_name_the_line(mission_model, tmp_path):
    path, s, mm = mission_model
    records = fly(mm, s, tmp_path / "sim.jsonl", seed=12)
    lines = _stream_lines(records)
    text = "\n".join(lines[:1] + ["{oops"] + lines[1:]) + "\n"
    log = tmp_path / "live.jsonl"
    r = CliRunner().invoke(main, ["monitor", str(path), "--observations", "-", "--log", str(log)], input=text)
    assert r.exit_code == 2 and "<stdin>:2:" in r.output and "not JSON" in r.output
    assert len(steps_of([json.loads(x) for x in log.read_text().splitlines()])) == 2


def test_collision_avoidance_mission(tmp_path):
    """The monitor knows nothing of the model: the encounter flies the same loop."""
    from tests.support import collision_toml

    p = tmp_path / "enc.toml"
    p.write_text(collision_toml(bands=5, own=2, intruder=2, horizon=4, threshold=0.5))
    r = CliRunner().invoke(
        main,
        [
            "monitor",
            str(p),
            "--seed",
            "3",
            "--true-q-gen",
            "0.2",
            "--true-q-agg",
            "0.3",
            "--log",
            str(tmp_path / "log.jsonl"),
            "--json",
        ],
    )
    assert r.exit_code in (0, 1, 5, 6), r.output  # core.outcomes: any mission outcome
    records = [json.loads(x) for x in (tmp_path / "log.jsonl").read_text().splitlines()]
    summary = records[-1]
    assert summary["outcome"] in ("goal", "crash")
    # the encounter is decided at t = 0 (4 steps), unless a wing fails before
    assert summary["steps"] == 4 if summary["outcome"] == "goal" else summary["steps"] <= 4
    assert {r["decision"]["action"] for r in steps_of(records) if r["decision"]} <= {
        "g_up",
        "g_flat",
        "g_down",
        "a_up",
        "a_down",
    }


@pytest.fixture(scope="module")
def mid_mission(tmp_path_factory):
    """A 5 x 5 mission with two targets, and the states a mission can plan from (flying, not between
    the two panels' sub-steps)."""
    folder = tmp_path_factory.mktemp("mid")
    path = write_scenario(
        folder,
        **{
            **MISSION,
            "name": "mid",
            "width": 5,
            "height": 5,
            "no_fly": (),
            "targets": ((4, 4), (0, 4)),
            "failure_level": 5,
            "prior_gen": (2, 30),
            "threshold": 0.7,
        },
    )
    mm = MissionModel(load_scenario(path), folder / "w")
    flying = [mm.valuation(i) for i in range(len(mm.table)) if mm.status(i) == "flying" and not mm.intermediate[i]]
    return path, flying


def _check_constrained_replanning(mid_mission, folder: Path, pick: int, agg: int) -> None:
    """verify --mode constrained --from-state: Storm's weighted-sum schedulers were wrong from moved
    initial states; the certificate (LP, multi(), Storm's Pmax) must now agree from every state."""
    path, flying = mid_mission
    state = flying[pick % len(flying)]
    arg = ",".join(f"{k}={v}" for k, v in state.items())
    r = CliRunner().invoke(
        main,
        [
            "verify",
            str(path),
            "--mode",
            "constrained",
            "--from-state",
            arg,
            "--posterior",
            f"q_agg={2 + agg}:20",
            "--out",
            str(folder / "v"),
            "--json",
            "--no-html",
        ],
    )
    assert r.exit_code in (0, 1, 3), r.output
    report = json.loads(r.output[r.output.index("{") :])
    assert report["certificate"]["ok"], [c for c in report["certificate"]["checks"] if not c["ok"]]
    assert report["from_state"] == state


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(pick=st.integers(0, 10_000), agg=st.integers(0, 6))
def test_constrained_replanning_certifies_from_any_state(mid_mission, tmp_path_factory, pick, agg):
    _check_constrained_replanning(mid_mission, tmp_path_factory.mktemp("from"), pick, agg)


@pytest.mark.slow
@settings(max_examples=24, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(pick=st.integers(0, 10_000), agg=st.integers(0, 6))
def test_constrained_replanning_certifies_from_many_states(mid_mission, tmp_path_factory, pick, agg):
    """The same from more states (the default run checks four)."""
    _check_constrained_replanning(mid_mission, tmp_path_factory.mktemp("from"), pick, agg)


def test_review_edge_cases(mission_model, tmp_path):
    """Bad inputs found in review: each a clear error with exit 2 (or a fresh start), never exit 4."""
    path, s, mm = mission_model
    records = fly(mm, s, tmp_path / "sim.jsonl", seed=12)
    lines = _stream_lines(records)
    # a stream that does not exist, and one with a byte that is not UTF-8
    r = CliRunner().invoke(
        main, ["monitor", str(path), "--observations", str(tmp_path / "nope.jsonl"), "--log", str(tmp_path / "a.jsonl")]
    )
    assert r.exit_code == 2 and "cannot read the observations" in r.output
    bad = tmp_path / "bad.jsonl"
    bad.write_bytes((lines[0] + "\n").encode() + b'{"action": "\xff"}\n')
    r = CliRunner().invoke(main, ["monitor", str(path), "--observations", str(bad), "--log", str(tmp_path / "b.jsonl")])
    assert r.exit_code == 2 and f"{bad}:2:" in r.output and "UTF-8" in r.output
    # a tampered log: a step that does not continue from the one before
    log = tmp_path / "log.jsonl"
    fly(mm, s, log, seed=12)
    recs = log.read_text().splitlines()
    third = json.loads(recs[3])
    third["state"]["x"] = (third["state"]["x"] + 1) % 4
    log.write_text("\n".join(recs[:3] + [json.dumps(third)]) + "\n")
    r = CliRunner().invoke(main, ["monitor", str(path), "--log", str(log), "--resume"])
    assert r.exit_code == 2 and f"{log}:" in r.output and "internal error" not in r.output
    # killed while writing the header: the first resume starts afresh
    torn = tmp_path / "torn.jsonl"
    torn.write_text(recs[0][:40])
    r = CliRunner().invoke(main, ["monitor", str(path), "--log", str(torn), "--resume", "--seed", "12"])
    assert r.exit_code in (0, 1, 5, 6), r.output  # core.outcomes: any mission outcome
    assert [strip_volatile(json.loads(x)) for x in torn.read_text().splitlines()] == [
        strip_volatile(json.loads(x)) for x in (tmp_path / "sim.jsonl").read_text().splitlines()
    ]


def test_unfinished_missions_state_no_cost_reduction(mission_model, tmp_path):
    _, s, mm = mission_model
    summary = fly(mm, s, tmp_path / "log.jsonl", seed=3, steps=1)[-1]
    assert summary["outcome"] == "steps_exhausted"
    assert summary["cost_reduction_percent"] is None and summary["initial_cost_split"] is None
