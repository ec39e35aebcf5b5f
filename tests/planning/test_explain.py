"""Explanations (``twinguard explain``, issue 27 items 1-2) on the paper's mission (a verify run and
two mission steps), collision avoidance and PRISM files: every path's probability re-computed from
a fresh build of the model equals the reported one, the critical masses sum to the crash
probability within the bounds, a violated verdict comes with a witness that Storm confirms on the
sub-model alone (and a set that is no witness is not confirmed), and every explanation follows its
schema."""

from __future__ import annotations

import json
import math
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from twinguard.generator.scenario import models_dir
from twinguard.verifier import storm
from twinguard.verifier.cli import main
from twinguard.verifier.core.validate import validate_file
from twinguard.verifier.planning import Checker, Spec
from twinguard.verifier.planning.explain_runs import explain_verify_run
from twinguard.verifier.planning.witness import check_witness

DATA = Path(__file__).resolve().parents[1] / "data"


def run(*args) -> str:
    r = CliRunner().invoke(main, [str(a) for a in args])
    assert r.exit_code in (0, 1, 3, 5, 6), r.output
    return r.stdout


def load(path: Path) -> dict:
    assert validate_file(path) == "twinguard.explanation/1"
    return json.loads(path.read_text())


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    out = tmp_path_factory.mktemp("explain") / "paper"
    run("verify", models_dir() / "paper_cvar.toml", "--out", out, "--no-html")
    return out


@pytest.fixture(scope="module")
def mission(tmp_path_factory):
    """The paper mission of seed 7 for 6 steps: its step 5 (the last planned one, whose map is
    policy_final.json) raises no_safe_scheduler; step 3 has no logged map."""
    out = tmp_path_factory.mktemp("explain") / "mission"
    run("monitor", models_dir() / "paper_cvar.toml", "--seed", 7, "--steps", 6, "--out", out, "--no-html")
    for t in (0, 3, 5):
        run("explain", out, "--step", t, "-k", 3)
    return out


def fresh(prism: Path, estimates: dict, constants: dict | None = None):
    """The model built again from its file at the estimates, as a reader of the explanation would."""
    built = storm.build(prism, constants or {}, values=estimates or None)
    return built, storm.export_arrays(built.model, labels=("goal", "crash"))


def walk(built, arrays, path: dict) -> Fraction:
    """The path's probability from the model's own transitions, exactly: each step's action found
    by name at its state, the successor by its valuation; the end is a crash state and no state
    before it is goal or crash."""
    states = [s["state"] for s in path["steps"]] + [path["end"]]
    index = [built.state_index(v) for v in states]
    goal, crash = arrays.labels["goal"], arrays.labels["crash"]
    assert crash[index[-1]] and not goal[index[-1]]
    assert not any(goal[i] or crash[i] for i in index[:-1])
    p = Fraction(1)
    for step, s, t in zip(path["steps"], index, index[1:]):
        lo, hi = int(arrays.groups[s]), int(arrays.groups[s + 1])
        rows = [c for c in range(lo, hi) if (arrays.action_of(c) or f"choice{c - lo}") == step["action"]]
        assert len(rows) == 1, step
        row = arrays.matrix[rows[0]]
        p *= sum((Fraction(float(v)) for c, v in zip(row.indices, row.data) if c == t), Fraction(0))
        p *= Fraction(step.get("action_probability", 1.0))
    return p


def check_paths(doc: dict, built, arrays) -> None:
    assert doc["paths"], "no crash path"
    start = doc["subject"]["from_state"]
    previous = math.inf
    for path in doc["paths"]:
        assert (path["steps"][0]["state"] if path["steps"] else path["end"]) == start
        exact = walk(built, arrays, path)
        b = path["probability"]
        assert float(exact) == b["value"] and Fraction(b["lower"]) <= exact <= Fraction(b["upper"])
        assert b["value"] <= previous  # most probable first
        previous = b["value"]
    cov = doc["coverage"]
    total = sum((walk(built, arrays, p) for p in doc["paths"]), Fraction(0))
    assert Fraction(cov["probability"]["lower"]) <= total <= Fraction(cov["probability"]["upper"])
    share = cov["share"]
    assert 0 < share["lower"] <= share["value"] <= share["upper"] <= 1


def check_masses(doc: dict) -> None:
    """The masses decompose the crash probability: their sum (stored rows, all of them here) lies
    within the crash probability's bounds, and every listed mass within its own."""
    crash, crit = doc["crash_probability"], doc["critical_states"]
    assert crit["certified"] and crit["states"] == len(crit["table"]["rows"])
    total = math.fsum(row[-1] for row in crit["table"]["rows"])
    assert crash["lower"] * (1 - 1e-9) <= total <= crash["upper"] * (1 + 1e-9)
    assert crit["total"]["lower"] <= crash["upper"] and crash["lower"] <= crit["total"]["upper"]
    for c in crit["listed"]:
        m, v = c["mass"], c["visits"]
        assert m["lower"] <= m["value"] <= m["upper"] and v["lower"] <= v["value"] <= v["upper"]
        assert m["value"] == pytest.approx(v["value"] * c["crash_step"], rel=1e-12)
    masses = [c["mass"]["value"] for c in crit["listed"]]
    assert masses == sorted(masses, reverse=True)


def witness_states(built, w: dict) -> np.ndarray:
    rows = w["states"]["rows"]
    names = w["states"]["variables"]
    return np.array([built.state_index(dict(zip(names, r))) for r in rows], dtype=np.int64)


def policy_probs(built, arrays, scheduler: Path) -> np.ndarray:
    """The scheduler file's probability per choice of a fresh build (states matched by valuation)."""
    doc = json.loads(scheduler.read_text())
    names = doc["variables"][:-1]
    probs = np.zeros(arrays.matrix.shape[0])
    for row in doc["states"]:
        s = built.state_index(dict(zip(names, row[:-1])))
        lo, hi = int(arrays.groups[s]), int(arrays.groups[s + 1])
        dist = row[-1] if isinstance(row[-1], dict) else {row[-1]: 1.0}
        for c in range(lo, hi):
            probs[c] = dist.get(arrays.action_of(c) or f"choice{c - lo}", 0.0)
    return probs


# ---------------------------------------------------------------------------------------------
# the paper's mission: a verify run


def test_verify_writes_an_explanation_of_the_paper_mission(paper):
    doc = load(paper / "explanation.json")
    report = json.loads((paper / "report.json").read_text())
    assert doc["subject"]["kind"] == "verify" and doc["subject"]["scheduler"]["file"] == "scheduler.json"
    assert doc["safety"] == report["results"]["scheduler_safety"] and doc["verdict"] == "holds"
    assert doc["witness"] is None and "proven >= p" in doc["witness_note"]
    assert len(doc["paths"]) == 10 and report["timings"]["explain"] > 0
    estimates = {k: e["value"] for k, e in report["estimates"].items()}
    built, arrays = fresh(paper / "paper_cvar.prism", estimates)
    check_paths(doc, built, arrays)
    check_masses(doc)
    s = doc["safety"]
    assert doc["crash_probability"]["value"] == pytest.approx(1 - s["value"], rel=1e-9)  # the model stops


def test_a_violated_paper_verdict_has_a_witness_storm_confirms_alone(paper):
    """The same min-cost scheduler against p = 0.947 (its safety is 0.946743): a witness of scope
    "scheduler"; Storm confirms it on a fresh build; the witness without its crash states, or
    with half its states, is no witness."""
    report = json.loads((paper / "report.json").read_text())
    report["threshold"] = 0.947
    doc = explain_verify_run(paper, report=report, k=2)
    assert doc["verdict"] == "violated"
    w = doc["witness"]
    assert w["scope"] == "scheduler" and w["confirmed"] and w["safety"]["upper"] < 0.947
    assert w["size"] < doc["chain"]["states"]
    estimates = {k: e["value"] for k, e in report["estimates"].items()}
    built, arrays = fresh(paper / "paper_cvar.prism", estimates)
    states = witness_states(built, w)
    probs = policy_probs(built, arrays, paper / "scheduler.json")
    checker = Checker(built.program, Spec())
    start = int(built.model.initial_states[0])
    ok, safety, size = check_witness(arrays, states, start, checker, 0.947, probs=probs)
    assert ok and size == len(states) + 1 and safety.upper < 0.947
    assert safety.lower <= w["safety"]["value"] <= safety.upper
    no_crash = states[~arrays.labels["crash"][states]]
    assert not check_witness(arrays, no_crash, start, checker, 0.947, probs=probs)[0]
    assert not check_witness(arrays, states[: len(states) // 2], start, checker, 0.947, probs=probs)[0]


# ---------------------------------------------------------------------------------------------
# the paper's mission: mission steps


def test_a_mission_step_is_explained_from_its_logged_map(mission):
    doc = load(mission / "explanation-t0.json")
    assert doc["subject"]["kind"] == "mission step" and doc["subject"]["step"] == 0
    assert "logged policy map policy_t0.json" in doc["subject"]["scheduler"]["source"]
    log = [json.loads(x) for x in (mission / "mission.jsonl").read_text().splitlines()]
    step0 = next(r for r in log if r.get("t") == 0)
    assert doc["safety"]["lower"] <= step0["plan"]["safety"]["value"] <= doc["safety"]["upper"]
    built, arrays = fresh(mission / "paper_cvar.prism", step0["estimates"])
    check_paths(doc, built, arrays)
    check_masses(doc)


def test_a_step_without_a_logged_map_is_replanned(mission):
    doc = load(mission / "explanation-t3.json")
    log = [json.loads(x) for x in (mission / "mission.jsonl").read_text().splitlines()]
    step = next(r for r in log if r.get("t") == 3)
    assert doc["subject"]["from_state"] == step["state"] and doc["subject"]["estimates"] == step["estimates"]
    assert "re-planned from scratch" in doc["subject"]["scheduler"]["source"]
    assert doc["subject"]["logged"]["policy"] == doc["subject"]["scheduler"]["objective"] == "min_cost"
    built, arrays = fresh(mission / "paper_cvar.prism", step["estimates"])
    check_paths(doc, built, arrays)
    check_masses(doc)


def test_the_alert_step_has_a_witness_for_every_scheduler(mission):
    doc = load(mission / "explanation-t5.json")
    log = [json.loads(x) for x in (mission / "mission.jsonl").read_text().splitlines()]
    step = next(r for r in log if r.get("t") == 5)
    assert step["alert"]["kind"] == "no_safe_scheduler"
    assert doc["subject"]["from_state"] == step["state"]
    assert "policy_final.json (max_safety at t=5)" in doc["subject"]["scheduler"]["source"]
    assert doc["verdict"] == "violated"
    w = doc["witness"]
    assert w["scope"] == "every scheduler" and w["confirmed"] and w["depth"] >= 1
    built, arrays = fresh(mission / "paper_cvar.prism", step["estimates"])
    start = built.state_index(step["state"])
    storm.with_initial_state(built.model, start)
    check_paths(doc, built, arrays)
    check_masses(doc)
    checker = Checker(built.program, Spec())
    states = witness_states(built, w)
    ok, safety, _ = check_witness(arrays, states, start, checker, 0.9)
    assert ok and safety.upper < 0.9
    fewer = states[: max(1, len(states) // 3)]  # a third of them: some scheduler escapes to the safe sink
    assert not check_witness(arrays, fewer, start, checker, 0.9)[0]


# ---------------------------------------------------------------------------------------------
# collision avoidance and PRISM files


def test_collision_avoidance_is_explained(tmp_path):
    out = tmp_path / "ca"
    run("verify", "collision_avoidance", "--out", out)
    doc = load(out / "explanation.json")
    report = json.loads((out / "report.json").read_text())
    built, arrays = fresh(out / "collision_avoidance.prism", {k: e["value"] for k, e in report["estimates"].items()})
    check_paths(doc, built, arrays)
    check_masses(doc)
    page = (out / "report.html").read_text()
    assert 'id="explanation"' in page and not list((out / "figures").glob("critical_*.svg"))  # a table, no grid


def test_a_cyclic_prism_file_gets_a_witness_for_every_scheduler(tmp_path):
    """ring.prism loops back and crashes with 1 % a step: no scheduler reaches p = 0.9."""
    out = tmp_path / "ring"
    run("verify", DATA / "ring.prism", "--threshold", 0.9, "--out", out, "--no-html")
    doc = load(out / "explanation.json")
    built, arrays = fresh(DATA / "ring.prism", {})
    check_paths(doc, built, arrays)
    check_masses(doc)
    assert any(len(p["steps"]) > len({json.dumps(s["state"]) for s in p["steps"]}) for p in doc["paths"])  # loops
    w = doc["witness"]
    assert w["scope"] == "every scheduler" and w["confirmed"]
    checker = Checker(built.program, Spec().without_done())
    start = int(built.model.initial_states[0])
    assert check_witness(arrays, witness_states(built, w), start, checker, 0.9)[0]
    assert not check_witness(arrays, np.array([start]), start, checker, 0.9)[0]


def test_a_randomised_constrained_scheduler_names_the_action_probabilities(tmp_path):
    out = tmp_path / "corridor"
    prism = DATA / "explain_corridor.prism"
    args = ("--param", "qg=0.02", "--param", "qa=0.2", "--threshold", 0.96, "--mode", "constrained")
    run("verify", prism, *args, "--out", out, "--no-html")
    doc = load(out / "explanation.json")
    assert doc["subject"]["scheduler"]["file"] == "scheduler_constrained.json" and doc["chain"]["randomised"]
    built, arrays = fresh(prism, {"qg": 0.02, "qa": 0.2})
    probs = policy_probs(built, arrays, out / "scheduler_constrained.json")
    mixed = [s for p in doc["paths"] for s in p["steps"] if "action_probability" in s]
    assert mixed
    for s in mixed:  # the file's probability of the action at that state
        i = built.state_index(s["state"])
        lo, hi = int(arrays.groups[i]), int(arrays.groups[i + 1])
        row = next(c for c in range(lo, hi) if arrays.action_of(c) == s["action"])
        assert s["action_probability"] == probs[row] and 0 < probs[row] < 1
    check_paths(doc, built, arrays)
    check_masses(doc)
