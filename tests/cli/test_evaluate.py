"""``twinguard evaluate``: a stored scheduler at a point reproduces verify's numbers; over a box its
bounds hold at every point of the box (Storm on the instantiated induced chain); files that do not
match the model are refused with the file, the field or the state named, exit 2."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from types import SimpleNamespace

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.support import TINY_GRID, one_worker, write_scenario
from twinguard.verifier import storm
from twinguard.verifier.cli import main
from twinguard.verifier.planning import Checker
from twinguard.verifier.planning.evaluate import Evaluator
from twinguard.verifier.planning.stored import read_scheduler

pytestmark = one_worker(__name__)

REGION = "0.05<=q_gen<=0.12,0.1<=q_agg<=0.25"
BOX = {"q_gen": (0.05, 0.12), "q_agg": (0.1, 0.25)}


def cli(*args):
    """verify in a child process (as a user runs it); evaluate in-process through click."""
    if args[0] == "verify":
        return subprocess.run([sys.executable, "-m", "twinguard", *map(str, args)], capture_output=True, text=True)
    r = CliRunner().invoke(main, [str(a) for a in args])
    return SimpleNamespace(returncode=r.exit_code, stdout=r.stdout, stderr=r.stderr)


def evaluate(*args):
    from twinguard.verifier.core.validate import validate

    out = cli("evaluate", *args, "--json")
    assert out.returncode in (0, 1, 3), out.stderr
    doc = json.loads(out.stdout)
    assert validate(doc) == "twinguard.evaluation/1"  # the shipped schema
    return doc, out.returncode


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("evaluate")
    path = write_scenario(
        tmp,
        **TINY_GRID,
        threshold=0.9,
    )
    reports = {}
    for mode, extra in (("penalty", ()), ("constrained", ("--threshold", "0.97"))):
        out = cli("verify", path, "--mode", mode, *extra, "-o", tmp / mode, "--json", "--no-html", "-q")
        assert out.returncode in (0, 1, 3), out.stderr
        reports[mode] = json.loads(out.stdout)
    return tmp, reports


@pytest.fixture(scope="module")
def boxes(runs):
    tmp, _ = runs
    return {
        "deterministic": evaluate(tmp / "penalty", "--region", REGION)[0],
        "randomised": evaluate(tmp / "constrained" / "scheduler_constrained.json", "--region", REGION)[0],
    }


@pytest.fixture(scope="module")
def evaluators(runs):
    tmp, _ = runs
    prism = tmp / "penalty" / "tiny.prism"
    return {
        "deterministic": Evaluator(prism, read_scheduler(tmp / "penalty" / "scheduler.json")),
        "randomised": Evaluator(prism, read_scheduler(tmp / "constrained" / "scheduler_constrained.json")),
    }


def test_evaluate_at_verifys_estimates_reproduces_verifys_numbers(runs):
    tmp, reports = runs
    doc, code = evaluate(tmp / "penalty")  # a run folder: its scheduler, at its estimates
    r = reports["penalty"]
    assert code == 0 and "verdict" not in doc and doc["scheduler"]["path"].endswith("scheduler.json")
    assert doc["point"] == {k: e["value"] for k, e in r["estimates"].items()}
    for mine, theirs in (
        (doc["safety"], r["results"]["scheduler_safety"]),
        (doc["cost"], r["results"]["scheduler_cost"]),
    ):
        assert mine["value"] == pytest.approx(theirs["value"], rel=1e-9)
        assert mine["lower"] <= theirs["upper"] and theirs["lower"] <= mine["upper"]
    # the randomised constrained policy, given explicitly at the same point
    q = doc["point"]
    doc, _ = evaluate(tmp / "constrained" / "scheduler_constrained.json", "--q-gen", q["q_gen"], "--q-agg", q["q_agg"])
    optimal = reports["constrained"]["constrained"]["optimal"]["storm"]
    assert doc["scheduler"]["randomised"] and doc["scheduler"]["kind"] == "memoryless randomised"
    assert doc["safety"]["value"] == pytest.approx(optimal["safety"]["value"], rel=1e-9)
    assert doc["cost"]["value"] == pytest.approx(optimal["cost"]["value"], rel=1e-9)


def test_the_box_document_bounds_the_corners(boxes):
    for kind, doc in boxes.items():
        assert set(doc) >= {"schema", "scheduler", "region", "safety", "cost", "corners"} and "point" not in doc
        assert {n: tuple(v) for n, v in doc["region"]["parameters"].items()} == BOX
        assert len(doc["corners"]) == 4
        for what in ("safety", "cost"):
            b = doc[what]
            assert b["lower"] <= b["value"] <= b["upper"]
            for k in doc["corners"]:
                assert b["lower"] <= k[what]["value"] <= b["upper"]
        assert doc["safety"]["value"] == min(k["safety"]["value"] for k in doc["corners"])
    assert boxes["deterministic"]["lifting"]["worst_case"]["safety"] is not None  # Storm proved it
    assert boxes["randomised"]["lifting"] is None  # no lifting of a mixture


def _storm_induced(ev, q):
    """Storm's own induced chain of the deterministic file at q (set_choices/induced)."""
    mdp = ev.built.instantiate(q)
    table = storm.state_values(mdp, ev.built.program, ev.built.variables)
    arrays = storm.export_arrays(mdp)
    choices = []
    for s in range(mdp.nr_states):
        dist = ev.stored.table.get(ev.matcher.key(table[s]))
        lo, hi = int(arrays.groups[s]), int(arrays.groups[s + 1])
        names = [arrays.action_of(c) for c in range(lo, hi)]
        choices.append(names.index(next(iter(dist))) if dist else 0)
    checker = Checker(ev.built.program)
    sched = storm.set_choices(checker.scheduler(mdp, "min_cost"), choices)
    dtmc = storm.induced(mdp, sched, what="applying the stored scheduler")
    return checker.safety(dtmc, dtmc=True, stopping=True), checker.value(dtmc, "dtmc_cost")


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(u=st.floats(0, 1), v=st.floats(0, 1))
def test_storm_at_random_points_of_the_box_lies_within_the_box_bounds(boxes, evaluators, u, v):
    q = {n: lo + t * (hi - lo) for (n, (lo, hi)), t in zip(BOX.items(), (u, v))}
    for kind, ev in evaluators.items():
        at, doc = ev.at(q), boxes[kind]
        assert doc["safety"]["lower"] <= at["safety"].lower and at["safety"].upper <= doc["safety"]["upper"]
        assert doc["cost"]["lower"] <= at["cost"].lower and at["cost"].upper <= doc["cost"]["upper"]
    safety, cost = _storm_induced(evaluators["deterministic"], q)
    assert boxes["deterministic"]["safety"]["lower"] <= safety.lower <= boxes["deterministic"]["safety"]["upper"]
    assert boxes["deterministic"]["cost"]["lower"] <= cost.lower <= boxes["deterministic"]["cost"]["upper"]


def test_threshold_gives_a_verdict_and_its_exit_code(runs, boxes):
    tmp, _ = runs
    low = boxes["deterministic"]["safety"]["lower"]
    doc, code = evaluate(tmp / "penalty", "--region", REGION, "--threshold", round(low - 0.01, 3))
    assert (doc["verdict"], code) == ("holds", 0)
    doc, code = evaluate(tmp / "penalty", "--region", REGION, "--threshold", 0.999)
    assert (doc["verdict"], code) == ("violated", 1)  # a corner lies below 0.999


def test_from_state_and_a_state_the_scheduler_does_not_cover(runs):
    tmp, _ = runs
    doc, _ = evaluate(tmp / "penalty", "--from-state", "x=0,y=2,z1=2,z2=2", "--q-gen", 0.1, "--q-agg", 0.2)
    assert doc["from_state"]["z1"] == 2 and 0 < doc["safety"]["value"] < 1
    # a file computed from another state (its initial_state) starts there by default
    moved = _broken(
        tmp,
        "moved.json",
        lambda d: d.update(initial_state=next(i for i, r in enumerate(d["states"]) if r[:6] == [0, 2, 0, 2, 2, 0])),
    )
    again, _ = evaluate(moved, "--q-gen", 0.1, "--q-agg", 0.2)
    assert again["from_state"] == doc["from_state"] and again["safety"] == doc["safety"]
    out = cli("evaluate", tmp / "penalty", "--from-state", "x=3,y=0", "--q-gen", 0.1, "--q-agg", 0.2)
    assert out.returncode == 2 and "scheduler.json" in out.stderr and "(x=3, y=0" in out.stderr, out.stderr
    assert "Traceback" not in out.stderr


def _broken(tmp, name, edit):
    doc = json.loads((tmp / "penalty" / "scheduler.json").read_text())
    edit(doc)
    path = tmp / "penalty" / name
    path.write_text(json.dumps(doc))
    return path


def test_files_that_do_not_match_are_input_errors_naming_file_and_field(runs):
    tmp, _ = runs
    model = ("--model", tmp / "penalty" / "tiny.prism", "--q-gen", 0.1, "--q-agg", 0.2)

    def rename(d):
        d["variables"][0] = "xx"

    def bad_action(d):
        d["states"][0][-1] = "teleport"

    def bad_sum(d):
        d["states"][0][-1] = {d["states"][0][-1]: 0.5}

    def drop_initial(d):
        d["states"].pop(d["initial_state"])
        d["initial_state"] = None  # then the model's initial state is the start

    cases = [
        (rename, "variables"),
        (bad_action, "teleport"),
        (bad_sum, "states[0].action"),
        (drop_initial, "does not cover the state (x=0, y=0"),
    ]
    for k, (edit, words) in enumerate(cases):
        path = _broken(tmp, f"bad{k}.json", edit)
        out = cli("evaluate", path, *model)
        assert out.returncode == 2 and str(path) in out.stderr and words in out.stderr, out.stderr
    out = cli("evaluate", tmp / "penalty" / "report.json", *model)
    assert out.returncode == 2 and "schema" in out.stderr
    for args, words in (
        ((tmp / "penalty", "--region", REGION, "--q-gen", 0.1), "not both"),
        ((tmp / "penalty", "--q-gen", 0.1), "missing: q_agg"),
        ((tmp / "penalty", "--region", "0.1<=q_gen<=0.2"), "missing: q_agg"),
        ((tmp / "nowhere",), "no such"),
    ):
        out = cli("evaluate", *args)
        assert out.returncode == 2 and words in out.stderr and "Traceback" not in out.stderr, out.stderr


def test_a_robust_run_folder_picks_its_robust_plan(runs, tmp_path):
    tmp, _ = runs
    run = tmp_path / "robust"
    run.mkdir()
    shutil.copy(tmp / "penalty" / "tiny.prism", run)
    shutil.copy(tmp / "penalty" / "scheduler.json", run / "scheduler.json")
    robust = json.loads((tmp / "constrained" / "scheduler_constrained_deterministic.json").read_text())
    (run / "scheduler_robust.json").write_text(json.dumps(robust))
    report = json.loads((tmp / "penalty" / "report.json").read_text())
    report["robust"] = {"scheduler": {"path": str(run / "scheduler_robust.json")}}
    (run / "report.json").write_text(json.dumps(report))
    doc, _ = evaluate(run)
    assert doc["scheduler"]["path"].endswith("scheduler_robust.json") and "robust" in doc["scheduler"]["picked"]


def test_a_region_shows_its_stages_and_corners_and_takes_quiet_and_verbose(runs):
    # issue 24, item 14: evaluate --region said nothing while it worked, and had no -q/-v
    tmp, _ = runs
    normal = cli("evaluate", tmp / "penalty", "--region", REGION)
    assert normal.returncode == 0, normal.stderr
    stages = [x for x in normal.stderr.splitlines() if x.startswith("[twinguard] ")]
    assert stages[0] == "[twinguard] building the model " + next((tmp / "penalty").glob("*.prism")).name
    assert sum("robust value iteration over the box" in x for x in stages) == 4
    assert [x.split(":")[0] for x in stages if " corner " in x] == [f"[twinguard] corner {i}/4" for i in (1, 2, 3, 4)]
    assert sum("parameter lifting" in x for x in stages) == 2  # a deterministic scheduler: proven again
    assert "[twinguard]" not in normal.stdout and "safety over the box" in normal.stdout
    assert not any("safety " in x for x in stages)  # the numbers found are -v's
    quiet = cli("evaluate", tmp / "penalty", "--region", REGION, "-q")
    assert quiet.returncode == 0 and quiet.stderr == "" and quiet.stdout == normal.stdout
    verbose = cli("evaluate", tmp / "penalty", "--region", REGION, "-v")
    assert sum(x.startswith("[twinguard] corner ") and ": safety " in x for x in verbose.stderr.splitlines()) == 4
    assert verbose.stdout == normal.stdout
    point = cli("evaluate", tmp / "penalty", "--q-gen", "0.1", "--q-agg", "0.2")
    assert "[twinguard] the policy's induced chain at q_gen=0.1, q_agg=0.2" in point.stderr, point.stderr
