"""``twinguard evaluate MISSION_DIR --step T`` on real flown missions (a scenario, the same scenario on
the storm planner, and the rover with its twin file): at the step's logged estimates the policy's
safety and cost are the logged plan's within their bounds; at a moved point they are those of the
same policy evaluated independently (the reference solve of ``twinguard.testing`` on the policy the
test reads from the logged map, or on the scheduler ``verify --param ... --from-state ...`` computes
at the step before a pipelined step); a box contains its corners; bad input is exit 2 naming the
file and the step."""

from __future__ import annotations

import json
import subprocess
import sys
from types import SimpleNamespace

import pytest
from click.testing import CliRunner

from tests.support import TINY_GRID, one_worker, write_scenario
from twinguard.generator.scenario import models_dir
from twinguard.verifier.cli import main
from twinguard.verifier.core.validate import validate
from twinguard.verifier.testing import reference_evaluation, reference_model

pytestmark = one_worker(__name__)

ROVER, TWIN = models_dir() / "rover.prism", models_dir() / "rover.toml"


def run(*args):
    """monitor and verify in a child process, as a user runs them."""
    out = subprocess.run([sys.executable, "-m", "twinguard", *map(str, args)], capture_output=True, text=True)
    return out


def evaluate(*args):
    r = CliRunner().invoke(main, ["evaluate", *map(str, args)])
    return SimpleNamespace(returncode=r.exit_code, stdout=r.stdout, stderr=r.stderr)


def evaluate_json(*args) -> dict:
    out = evaluate(*args, "--json", "-q")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert validate(doc) == "twinguard.evaluation/1"
    return doc


def steps(folder) -> list[dict]:
    rows = [json.loads(line) for line in (folder / "mission.jsonl").read_text().splitlines()]
    return [r for r in rows if r.get("kind") == "step"]


@pytest.fixture(scope="module")
def missions(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("evalstep")
    scenario = write_scenario(
        tmp,
        **TINY_GRID,
        threshold=0.9,
        true_gen=0.05,
        true_agg=0.2,
    )
    flown = {
        "scenario": ("monitor", scenario, "--seed", 2),
        "storm": ("monitor", scenario, "--seed", 2, "--planner", "storm", "--steps", 3),
        "rover": ("monitor", ROVER, "--twin", TWIN, "--seed", 1),
    }
    out = {}
    for name, args in flown.items():
        folder = tmp / name
        r = run(*args, "--out", folder, "--no-html", "-q")
        assert r.returncode in (0, 6), r.stderr
        out[name] = folder
    return tmp, out


def _overlap(a: dict, b: dict) -> bool:
    return a["lower"] <= b["upper"] * (1 + 1e-9) + 1e-12 and b["lower"] <= a["upper"] * (1 + 1e-9) + 1e-12


@pytest.mark.parametrize("name", ["scenario", "storm", "rover"])
def test_at_the_logged_estimates_the_policy_has_the_logged_safety_and_cost(missions, name):
    _, folders = missions
    folder = folders[name]
    planned = [r for r in steps(folder) if r.get("plan")]
    picked = planned if len(planned) <= 4 else [planned[0], planned[1], planned[len(planned) // 2], planned[-1]]
    routes = set()
    for r in picked:
        doc = evaluate_json(folder, "--step", r["t"])
        m = doc["mission_step"]
        routes.add(r["plan"]["route"])
        assert doc["point"] == r["estimates"] and doc["from_state"] == r["state"], r["t"]
        assert m["t"] == r["t"] and m["agreement"]["safety"] and m["agreement"]["cost"], (r["t"], m)
        # the check the document reports, made again here on the logged plan
        assert _overlap(doc["safety"], r["plan"]["safety"]), (r["t"], doc["safety"], r["plan"]["safety"])
        assert _overlap(doc["cost"], r["plan"]["expected_cost_to_go"]), r["t"]
        assert m["from_logged_map"] == ("policy map" in m["source"])
    expected = {"scenario": {"full", "pipelined"}, "storm": {"storm"}, "rover": {"full", "pipelined"}}[name]
    assert routes == expected
    text = evaluate(folder, "--step", picked[-1]["t"], "-q").stdout
    assert "agrees with the logged plan: safety and cost" in text


def _map_policy(folder, name: str) -> dict:
    """The logged policy map read here, as the reference takes a scheduler: valuation -> action."""
    doc = json.loads((folder / name).read_text())
    return {tuple(row[:-1]): row[-1] for row in doc["states"]}


def _moved(estimates: dict, factor: float) -> dict:
    return {k: min(0.95, v * factor) for k, v in estimates.items()}


def _params(q: dict) -> list[str]:
    return [x for k, v in q.items() for x in ("--param", f"{k}={v!r}")]


def test_at_a_moved_point_it_is_the_reference_solve_of_the_logged_map(missions):
    _, folders = missions
    for name, constants in (("scenario", None), ("rover", {"N": 12})):
        folder = folders[name]
        r0 = steps(folder)[0]
        q = _moved(r0["estimates"], 0.6)
        doc = evaluate_json(folder, "--step", 0, *_params(q))
        assert "mission_step" in doc and "agreement" not in doc["mission_step"]
        prism = next(folder.glob("*.prism"))
        ref = reference_evaluation(
            reference_model(prism, constants=constants),
            _map_policy(folder, "policy_t0.json"),
            q,
            from_state=r0["state"],
        )
        assert _overlap(doc["safety"], ref.safety.as_dict()), name
        assert _overlap(doc["cost"], ref.cost.as_dict()), name


def test_a_pipelined_step_flew_the_min_cost_scheduler_of_the_step_before(missions, tmp_path):
    """At a moved point, the pipelined step's policy is verify's min-cost scheduler at the step
    before (its estimates, its state), evaluated from the step's state by the reference solve."""
    _, folders = missions
    folder = folders["rover"]
    logged = steps(folder)
    t = next(r["t"] for r in logged if r.get("plan", {}) and r["plan"]["route"] == "pipelined" and r["t"] >= 2)
    before, step = logged[t - 1], logged[t]
    start = ",".join(f"{k}={v}" for k, v in before["state"].items())
    out = tmp_path / "verify"
    v = run("verify", ROVER, "--const", "N=12", *_params(before["estimates"]), "--from-state", start, "-o", out)
    assert v.returncode in (0, 1, 3), v.stderr
    for q in (step["estimates"], _moved(step["estimates"], 1.3), {"q_slip": 0.2, "q_wear": 0.08, "q_heat": 0.15}):
        args = ["--at-true"] if q.get("q_slip") == 0.2 else _params(q)
        doc = evaluate_json(folder, "--step", t, *args)
        assert doc["point"] == q
        ref = reference_evaluation(
            reference_model(ROVER, constants={"N": 12}), out / "scheduler.json", q, from_state=step["state"]
        )
        assert _overlap(doc["safety"], ref.safety.as_dict()) and _overlap(doc["cost"], ref.cost.as_dict()), q
    assert "step t=" in doc["mission_step"]["source"] and "pipelined" in doc["mission_step"]["source"]


def test_over_a_small_box_the_bounds_contain_the_corners(missions):
    _, folders = missions
    folder = folders["scenario"]
    r = steps(folder)[1]
    box = ",".join(f"{v * 0.9!r}<={k}<={v * 1.1!r}" for k, v in r["estimates"].items())
    doc = evaluate_json(folder, "--step", r["t"], "--region", box)
    assert len(doc["corners"]) == 4 and "agreement" not in doc["mission_step"]
    for what in ("safety", "cost"):
        b = doc[what]
        for corner in doc["corners"]:
            assert b["lower"] <= corner[what]["value"] <= b["upper"], (what, corner)
    # the step's own estimates lie in the box: their values too
    at = evaluate_json(folder, "--step", r["t"])
    assert doc["safety"]["lower"] <= at["safety"]["value"] <= doc["safety"]["upper"]
    assert doc["cost"]["lower"] <= at["cost"]["value"] <= doc["cost"]["upper"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("{s}", "--step", 99), "no step t=99"),
        (("{s}", "--step", "{last}"), "has no plan"),
        (("{s}",), "is a mission run: say which step to evaluate"),
        (("{empty}", "--step", 0), "no mission log"),
        (("{s}", "--step", 0, "--const", "N=3"), "are for a verify run"),
        (("{s}", "--step", 0, "--param", "q_gen=0.1", "--region", "0.1<=q_gen<=0.2,0.1<=q_agg<=0.2"), "give one of"),
        (("{s}", "--step", 0, "--from-state", "x=99"), "x=99"),
        (("{nomodel}", "--step", 0), ".prism, the mission's model"),
        (("{s}", "--at-true"), "--step T"),
    ],
)
def test_bad_input_is_exit_2_naming_the_file_and_step(missions, args, message):
    tmp, folders = missions
    s = folders["scenario"]
    nomodel = tmp / "nomodel"
    if not nomodel.exists():
        nomodel.mkdir()
        (nomodel / "mission.jsonl").write_bytes((s / "mission.jsonl").read_bytes())
    (tmp / "empty").mkdir(exist_ok=True)
    last = steps(s)[-1]["t"]
    fill = {"s": s, "empty": tmp / "empty", "nomodel": nomodel, "last": last}
    out = evaluate(*(str(a).format(**{k: str(v) for k, v in fill.items()}) for a in args))
    assert out.returncode == 2, (out.stdout, out.stderr)
    assert message in out.stderr and "Traceback" not in out.stderr, out.stderr


def test_a_robust_step_without_its_map_is_refused(missions, tmp_path):
    """A step only its logged map could give (a robust plan), with no map covering it: exit 2."""
    folder = tmp_path / "robust"
    r = run(
        "monitor", missions[0] / "tiny.toml", "--seed", 2, "--steps", 3, "--estimator", "robust",
        "--out", folder, "--no-html", "-q",
    )  # fmt: skip
    assert r.returncode in (0, 5, 6), r.stderr
    t = next(x["t"] for x in steps(folder) if x.get("plan") and x["t"] not in (0, 2))
    out = evaluate(folder, "--step", t)
    assert out.returncode == 2 and f"step t={t} flew" in out.stderr and "only its logged map" in out.stderr
    doc = evaluate_json(folder, "--step", 0)  # its logged map: the worst case over the box bounds the point
    assert doc["mission_step"]["agreement"]["safety"] and "credible box" in doc["mission_step"]["agreement"]["rule"]


def test_the_api_evaluates_a_step_and_the_agreement_rule_can_fail(missions):
    import dataclasses

    import twinguard
    from twinguard.verifier.core.bounds import Bounds
    from twinguard.verifier.planning.evaluate_step import agreement
    from twinguard.verifier.planning.mission_step import read_step

    folder = missions[1]["rover"]
    e = twinguard.evaluate(folder, step=0)
    assert e.exit_code == 0 and e.point == steps(folder)[0]["estimates"]
    assert e.document["mission_step"]["agreement"] == {
        "safety": True,
        "cost": True,
        "rule": "the bounds overlap the logged plan's",
    }
    step = read_step(folder, 0)
    assert agreement(step, e.safety, e.cost)["safety"]
    moved = dict(step.plan, safety={"value": 0.5, "lower": 0.5, "upper": 0.5})
    got = agreement(dataclasses.replace(step, plan=moved), e.safety, e.cost)
    assert not got["safety"] and got["cost"]
    assert not agreement(step, e.safety, Bounds(e.cost.value + 1, e.cost.lower + 1, e.cost.upper + 1))["cost"]
