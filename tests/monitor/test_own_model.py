"""Issue 25's "done when" on the bundled example that is not a UAV (models/rover.prism with its
twin file models/rover.toml): it flies; ``--resume`` after kill -9 gives the identical log; every
logged step re-verified from scratch with ``verify MODEL.prism --posterior ... --from-state ...``
gives the logged safety and cost within their bounds; ``campaign --workers 2`` gives its
statistics; a twin file's errors name the file, the line and the field."""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest
from click.testing import CliRunner

from tests.fuzz.test_kill_resume import records, run_to_completion, start
from twinguard.generator.scenario import models_dir
from twinguard.verifier.cli import main

ROVER = models_dir() / "rover.prism"
TWIN = models_dir() / "rover.toml"
SMALL = ["--const", "N=6"]  # a shorter traverse than the twin file's N = 12


@pytest.fixture(scope="module")
def flown(tmp_path_factory) -> tuple[Path, int]:
    log = tmp_path_factory.mktemp("rover") / "mission.jsonl"
    proc = start(["monitor", ROVER, "--twin", TWIN, *SMALL, "--seed", 4, "--log", log])
    err = proc.communicate(timeout=600)[1].decode()
    assert proc.returncode in (0, 1, 5), err
    return log, proc.returncode


def test_the_rover_flies_with_its_twin_file(flown):
    log, _ = flown
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    header, steps = rows[0], [r for r in rows if r["kind"] == "step"]
    assert header["schema"] == "twinguard.mission-log/2"
    assert header["learning"] == {"q_slip": "conjugate", "q_wear": "conjugate", "q_heat": "conjugate"}
    assert len(header["model_sha256"]) == 64 and header["twin"]["twin"]["name"] == "rover"
    assert rows[-1]["kind"] == "summary" and len(steps) >= 3
    # some fast drive taught two parameters at once (a product of factors of several parameters)
    assert any(len(set(s["observation"]["trial_parameters"])) >= 2 for s in steps if s["observation"])
    assert (log.parent / "rover.prism").read_bytes() == ROVER.read_bytes()


def test_resume_after_kill_9_gives_the_identical_log(flown, tmp_path):
    golden, code = flown
    log = tmp_path / "mission.jsonl"
    args = ["monitor", ROVER, "--twin", TWIN, *SMALL, "--seed", 4, "--log", log]
    got, made, err = run_to_completion(args, [*args, "--resume"], lambda: [log], random.Random(25), 2)
    assert "Traceback" not in err, err
    assert got == code and made >= 1
    assert records(log) == records(golden)


def _within(logged: dict, verified: dict) -> bool:
    """The two intervals share a point (each is sound: the truth lies in both)."""
    return max(logged["lower"], verified["lower"]) <= min(logged["upper"], verified["upper"]) + 1e-9


def test_every_logged_step_reverified_from_scratch_is_within_its_bounds(flown, tmp_path):
    log, _ = flown
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    steps = [r for r in rows if r["kind"] == "step" and r.get("plan")]
    assert steps
    for r in steps:
        post = [f"--posterior={k}={d['alpha']!r}:{d['beta']!r}" for k, d in r["posteriors"].items()]
        state = ",".join(f"{k}={v}" for k, v in r["state"].items())
        out = tmp_path / f"v{r['t']}"
        args = ["verify", str(ROVER), *SMALL, *post, "--from-state", state, "--threshold", "0.9"]
        res = CliRunner().invoke(main, [*args, "--json", "--no-html", "--out", str(out)])
        assert res.exit_code in (0, 1, 3), res.output
        doc = json.loads(res.stdout)
        assert {k: e["value"] for k, e in doc["estimates"].items()} == r["estimates"], r["t"]
        plan, results = r["plan"], doc["results"]
        assert _within(plan["min_cost"], results["min_cost"]), r["t"]
        assert _within(plan["min_cost_scheduler_safety"], results["scheduler_safety"]), r["t"]
        assert _within(plan["max_safety"], results["max_safety"]), r["t"]


def test_explain_any_logged_step_of_the_rovers_mission(flown, tmp_path):
    """``explain RUN_DIR --step T`` on a twin's mission folder: the model built with the twin's
    constants and labels from the log's header, at the step's logged state and estimates; the
    policy's safety within the logged bounds wherever the step was planned from scratch."""
    log, _ = flown
    folder = tmp_path / "run"
    folder.mkdir()
    for f in log.parent.iterdir():
        if f.is_file():
            (folder / f.name).write_bytes(f.read_bytes())
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    steps = [r for r in rows if r["kind"] == "step" and r.get("plan")]
    for r in steps[:2] + steps[-1:]:
        res = CliRunner().invoke(main, ["explain", str(folder), "--step", str(r["t"]), "--json"])
        assert res.exit_code == 0, res.output
        doc = json.loads(res.stdout)
        assert doc["subject"]["from_state"] == r["state"] and doc["subject"]["estimates"] == r["estimates"]
        if r["plan"].get("route") != "pipelined":  # the policy flown is the one re-planned (or logged)
            assert _within(r["plan"]["min_cost_scheduler_safety"], doc["safety"]), r["t"]
        # a pipelined step's policy is re-planned at the step before, where the engine computed it
        assert _within(r["plan"]["safety"], doc["safety"]), r["t"]
        assert (folder / f"explanation-t{r['t']}.json").is_file()


def test_a_campaign_of_the_rover_on_two_workers_gives_its_statistics(tmp_path):
    out = tmp_path / "campaign"
    args = ["campaign", str(ROVER), "--twin", str(TWIN), *SMALL, "--runs", "3", "--workers", "2"]
    res = CliRunner().invoke(main, [*args, "--no-html", "--out", str(out)])
    assert res.exit_code in (0, 1, 5), res.output
    doc = json.loads((out / "campaign.json").read_text())
    assert len(sorted(out.glob("mission-seed*.jsonl"))) == 3
    text = json.dumps(doc)
    assert "goal" in text and "crash" in text
    assert (out / "twin.toml").is_file()


@pytest.mark.parametrize(
    ("edit", "field", "line"),
    [
        (("N = 12", "N = [12]"), "constants.N", 11),
        (
            ('prior = { alpha = 2, beta = 10 }', 'prior = { alpha = -2, beta = 10 }'),
            "parameters.q_slip.prior.alpha",
            14,
        ),
        (("true = 0.2", "true = 1.5"), "parameters.q_slip.true", 15),
        (('threshold = 0.9', 'threshold = 2'), "verify.threshold", 28),
    ],
)
def test_a_twin_files_errors_name_the_file_the_line_and_the_field(tmp_path, edit, field, line):
    text = TWIN.read_text()
    assert edit[0] in text
    bad = tmp_path / "rover.toml"
    bad.write_text(text.replace(edit[0], edit[1], 1).replace('model = "rover.prism"', f'model = "{ROVER}"'))
    res = CliRunner().invoke(main, ["monitor", str(ROVER), "--twin", str(bad), "--log", str(tmp_path / "m.jsonl")])
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    assert f"{bad}:{line}: field '{field}'" in res.output, res.output
