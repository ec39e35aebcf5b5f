"""monitor --estimator robust through the command line (issue 16): every step is planned and
certified over the credible box of the current posteriors, the log records the box and follows its
schema, resume gives the same log, and --credibility needs the robust estimator."""

import json

from click.testing import CliRunner

from tests.support import write_scenario
from twinguard.verifier.cli import main
from twinguard.verifier.core.missionlog import strip_volatile
from twinguard.verifier.core.validate import validate_file


def test_a_robust_mission_records_its_box_at_every_step(tmp_path):
    path = write_scenario(
        tmp_path, name="rob", width=4, height=3, targets=((3, 2),), true_gen=0.05, true_agg=0.2, threshold=0.6
    )
    out = tmp_path / "run"
    r = CliRunner().invoke(
        main,
        [
            "monitor",
            str(path),
            "--estimator",
            "robust",
            "--credibility",
            "0.9",
            "--seed",
            "3",
            "-o",
            str(out),
            "--no-html",
            "-q",
        ],
    )
    assert r.exit_code in (0, 1, 5, 6), r.output
    log = out / "mission.jsonl"
    assert validate_file(log) == "twinguard.mission-log/2"
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert records[0]["settings"]["estimator"] == "robust" and records[0]["settings"]["credibility"] == 0.9
    planned = [x for x in records if x["kind"] == "step" and x.get("plan")]
    assert planned
    for rec in planned:
        p = rec["plan"]
        assert p["route"] == "robust"
        for name, (lo, hi) in p["region"]["parameters"].items():
            assert 0 < lo <= rec["estimates"][name] <= hi < 1  # the CVaR point lies in its box
        assert p["safety"]["lower"] <= p["safety"]["upper"]
        if p["verdict"] == "holds":
            assert p["safety"]["lower"] >= 0.6
    # resume from the log alone gives the same records
    cut = out / "cut.jsonl"
    cut.write_text("\n".join(log.read_text().splitlines()[:2]) + "\n")
    r2 = CliRunner().invoke(main, ["monitor", str(path), "--log", str(cut), "--resume", "--no-html", "-q"])
    assert r2.exit_code == r.exit_code, r2.output
    again = [strip_volatile(json.loads(line)) for line in cut.read_text().splitlines()]
    assert again == [strip_volatile(x) for x in records]


def test_credibility_needs_the_robust_estimator(tmp_path):
    path = write_scenario(tmp_path, name="rob2", width=3, height=3, true_gen=0.05, true_agg=0.2)
    r = CliRunner().invoke(
        main, ["monitor", str(path), "--estimator", "cvar", "--credibility", "0.9", "-o", str(tmp_path / "x")]
    )
    assert r.exit_code == 2 and "--credibility" in r.output
