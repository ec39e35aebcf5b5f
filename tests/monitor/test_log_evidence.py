"""The mission log is evidence: a changed record is refused, by its hash chain or because the log's
own inputs give another record; a resumed run restores every file of its folder."""

from __future__ import annotations

import json
import shutil

import pytest
from click.testing import CliRunner

from tests.support import write_log, write_scenario
from twinguard.verifier.cli import main
from twinguard.verifier.core.missionlog import strip_volatile


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    base = tmp_path_factory.mktemp("evidence")
    (base / "in").mkdir()
    scen = write_scenario(base / "in", width=4, height=3, targets=((3, 2),), true_gen=0.1, true_agg=0.2)
    log = base / "run" / "mission.jsonl"
    r = CliRunner().invoke(main, ["monitor", str(scen), "--seed", "4", "--log", str(log), "--no-html"])
    assert r.exit_code in (0, 1, 5, 6), r.output  # core.outcomes: any mission outcome
    return scen, log


def _copy(flown, tmp_path, keep=None):
    scen, log = flown
    run = tmp_path / "run"
    shutil.copytree(log.parent, run)
    lines = (run / "mission.jsonl").read_text().splitlines(keepends=True)
    if keep is not None:
        (run / "mission.jsonl").write_text("".join(lines[:keep]))
    return scen, run


def _records(run):
    return [json.loads(line) for line in (run / "mission.jsonl").read_text().splitlines()]


def _resume(scen, run):
    return CliRunner().invoke(
        main, ["monitor", str(scen), "--log", str(run / "mission.jsonl"), "--resume", "--no-html"]
    )


def test_a_record_edited_in_place_breaks_the_chain_at_its_line(flown, tmp_path):
    scen, run = _copy(flown, tmp_path, keep=4)
    recs = _records(run)
    recs[2]["plan"]["verdict"] = "holds" if recs[2]["plan"]["verdict"] != "holds" else "violated"
    (run / "mission.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    r = _resume(scen, run)
    assert r.exit_code == 2 and "mission.jsonl:3: line 3 was changed after it was written" in r.stderr
    r = CliRunner().invoke(main, ["report", str(run)])
    assert r.exit_code == 2 and "line 3" in r.stderr


@pytest.mark.parametrize(
    "edit,fragment",
    [
        (
            lambda recs: recs[-1]["decision"].update(
                action="gentle_east" if recs[-1]["decision"]["action"] != "gentle_east" else "gentle_north"
            ),
            "is not what the log's own inputs give",
        ),
        (lambda recs: recs[2]["estimates"].update(q_gen=0.5), "the estimates do not follow"),
        (lambda recs: recs[2]["posteriors"]["q_gen"].update(alpha=9.0), "the posteriors do not follow"),
        (lambda recs: recs[0]["priors"]["q_gen"].update(beta=3.0), "priors"),
        # resume takes the options from the header: the edited threshold is then caught by the re-plan
        (lambda recs: recs[0]["settings"].update(threshold=0.5), "is not what the log's own inputs give"),
    ],
)
def test_an_edit_with_its_hashes_recomputed_is_still_refused(flown, tmp_path, edit, fragment):
    scen, run = _copy(flown, tmp_path, keep=5)
    recs = _records(run)
    edit(recs)
    write_log(run / "mission.jsonl", recs)
    before = (run / "mission.jsonl").read_text()
    r = _resume(scen, run)
    assert r.exit_code == 2 and fragment in r.stderr, r.output
    assert (run / "mission.jsonl").read_text() == before  # nothing appended to a refused log


def test_a_finished_log_is_checked_not_trusted(flown, tmp_path):
    scen, run = _copy(flown, tmp_path)
    recs = _records(run)
    assert recs[-1]["kind"] == "summary"
    recs[-1]["actual_cost"] = 1.0
    write_log(run / "mission.jsonl", recs)
    r = _resume(scen, run)
    assert r.exit_code == 2 and "the summary is not what the log's own inputs give" in r.stderr


def test_a_kill_after_the_first_record_loses_no_file(flown, tmp_path):
    """Killed right after t = 0 was logged: policy_t0.json was never written. The resumed run
    writes it, and every file of the folder, as the uninterrupted run did."""
    scen, run = _copy(flown, tmp_path, keep=2)
    for name in ("policy_t0.json", "policy_final.json"):
        (run / name).unlink()
    r = _resume(scen, run)
    assert r.exit_code in (0, 1, 5, 6), r.output  # core.outcomes: any mission outcome
    _, original = flown
    for name in ("policy_t0.json", "policy_final.json"):
        assert (run / name).read_text() == (original.parent / name).read_text(), name
    assert [strip_volatile(x) for x in _records(run)] == [
        strip_volatile(json.loads(x)) for x in original.read_text().splitlines()
    ]


def test_a_finished_run_missing_its_last_policy_map_gets_it_back(flown, tmp_path):
    scen, run = _copy(flown, tmp_path)
    (run / "policy_final.json").unlink()
    r = _resume(scen, run)
    assert r.exit_code in (0, 1, 5, 6), r.output  # core.outcomes: any mission outcome
    assert (run / "policy_final.json").read_text() == (flown[1].parent / "policy_final.json").read_text()
