"""``twinguard explain`` as a user runs it: what it writes and prints, ``verify --no-explain``, and
bad input -- a missing folder, a mission without --step, --step on a verify run, a step the log
does not have, a file it must not replace -- refused with a message and exit 2; a broken
explanation refused by the schema at the JSON path of the problem."""

from __future__ import annotations

import copy
import json

import pytest
from click.testing import CliRunner

from tests.support import write_scenario
from twinguard.verifier.cli import main
from twinguard.verifier.core.errors import TwinguardError
from twinguard.verifier.core.validate import validate, validate_file

TINY = dict(width=3, height=3, targets=((2, 2),), failure_level=3, prior_gen=(2, 20), prior_agg=(2, 8))


def cli(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("explain-cli")
    scenario = write_scenario(root, threshold=0.9, true_gen=0.1, true_agg=0.3, **TINY)
    r = cli("verify", scenario, "--out", root / "v", "--no-html", "--threshold", 0.99)
    assert r.exit_code == 1, r.output  # violated: the tiny mission is not that safe
    r = cli("monitor", scenario, "--seed", 1, "--steps", 3, "--out", root / "m", "--no-html")
    assert r.exit_code in (0, 1, 5, 6), r.output
    return root, scenario


def test_verify_writes_the_explanation_and_explain_writes_it_again(runs):
    root, _ = runs
    first = json.loads((root / "v" / "explanation.json").read_text())
    assert first["verdict"] == "violated" and first["witness"]["confirmed"]
    r = cli("explain", root / "v", "-k", 3)
    assert r.exit_code == 0, r.output
    assert "most probable crash paths (k = 3)" in r.stdout and "confirmed by Storm: yes" in r.stdout
    again = json.loads((root / "v" / "explanation.json").read_text())
    assert len(again["paths"]) <= 3 and again["paths"] == first["paths"][: len(again["paths"])]
    strip = lambda d: {k: v for k, v in d.items() if k not in ("timings", "paths", "k", "coverage")}
    assert strip(again) == strip(first)  # the same explanation, but for k and the wall clock


def test_json_and_out_file(runs, tmp_path):
    root, _ = runs
    target = tmp_path / "mine.json"
    r = cli("explain", root / "v", "--json", "-o", target)
    assert r.exit_code == 0, r.output
    printed = json.loads(r.stdout)
    assert validate(printed) == validate_file(target) == "twinguard.explanation/1"
    assert printed["paths"] == json.loads(target.read_text())["paths"]


def test_a_mission_step_and_its_file(runs):
    root, _ = runs
    r = cli("explain", root / "m", "--step", 1)
    assert r.exit_code == 0, r.output
    assert validate_file(root / "m" / "explanation-t1.json") == "twinguard.explanation/1"
    assert "explanation of step t=1" in r.stdout


def test_verify_no_explain_writes_none(runs, tmp_path):
    _, scenario = runs
    r = cli("verify", scenario, "--out", tmp_path / "v", "--no-html", "--no-explain")
    assert r.exit_code == 1, r.output
    assert not (tmp_path / "v" / "explanation.json").exists()
    assert "explain" not in json.loads((tmp_path / "v" / "report.json").read_text())["timings"]


@pytest.mark.parametrize(
    "args, words",
    [
        (("nowhere",), "no such run folder"),
        (("{m}",), "say which step to explain"),
        (("{v}", "--step", 1), "--step is for a mission"),
        (("{m}", "--step", 99), "no step t=99"),
        (("{m}", "--step", 1, "--const", "N=3"), "--const and --model are for a verify run"),
        (("{v}", "-k", 0), "0 is not in the range"),
    ],
)
def test_bad_input_is_refused_with_exit_2(runs, tmp_path, args, words):
    root, _ = runs
    args = [str(a).format(m=root / "m", v=root / "v") for a in args]
    r = cli("explain", *[a if a != "nowhere" else str(tmp_path / "nowhere") for a in args])
    assert r.exit_code == 2 and words in r.output and "Traceback" not in r.output


def test_a_file_twinguard_did_not_write_is_kept_unless_forced(runs, tmp_path):
    root, _ = runs
    precious = tmp_path / "notes.json"
    precious.write_text('{"mine": true}\n')
    r = cli("explain", root / "v", "-o", precious)
    assert r.exit_code == 2 and "not an explanation twinguard wrote" in r.output
    assert precious.read_text() == '{"mine": true}\n'
    assert cli("explain", root / "v", "-o", precious, "--force").exit_code == 0
    assert validate_file(precious) == "twinguard.explanation/1"


@pytest.mark.parametrize(
    "mutate, path",
    [
        (lambda d: d["paths"][0]["probability"].update(value=1.5), "$.paths[0].probability.value"),
        (lambda d: d["paths"][0]["steps"][0].pop("action"), "$.paths[0].steps[0]"),
        (lambda d: d.update(verdict="probably"), "$.verdict"),
        (lambda d: d["witness"].update(scope="some schedulers"), "$.witness.scope"),
        (
            lambda d: d["critical_states"]["listed"][0]["mass"].update(lower=-1),
            "$.critical_states.listed[0].mass.lower",
        ),
        (lambda d: d.pop("paths"), "$"),
    ],
)
def test_a_broken_explanation_is_refused_where_it_breaks(runs, mutate, path):
    root, _ = runs
    doc = json.loads((root / "v" / "explanation.json").read_text())
    assert validate(doc) == "twinguard.explanation/1"
    broken = copy.deepcopy(doc)
    mutate(broken)
    with pytest.raises(TwinguardError) as e:
        validate(broken)
    assert e.value.exit_code == 2 and e.value.field == path


COIN = """mdp
const double p;
module m
  s : [0..2] init 0;
  [a] s=0 -> p:(s'=1) + (1-p):(s'=2);
  [b] s=0 -> 0.5:(s'=1) + 0.5:(s'=2);
  [] s>0 -> true;
endmodule
rewards "cost"
  [a] true : 1;
  [b] true : 2;
endrewards
label "goal" = s=1;
label "crash" = s=2;
"""


def test_a_prism_run_with_an_unlabelled_command_is_explained_from_the_file_verify_was_given(tmp_path):
    """verify does not copy a PRISM file into its folder: explain finds it where the report says
    (or --model); the scheduler file's null action is the state's one unlabelled command."""
    prism = tmp_path / "in" / "coin.prism"
    prism.parent.mkdir()
    prism.write_text(COIN)
    out = tmp_path / "out"
    r = cli("verify", prism, "--param", "p=0.3", "--threshold", 0.4, "--out", out, "--no-html")
    assert r.exit_code == 1, r.output  # violated: the min-cost scheduler flies a (0.3), max safety 0.5
    doc = json.loads((out / "explanation.json").read_text())
    assert doc["witness"]["scope"] == "scheduler" and doc["witness"]["confirmed"]
    assert [s["action"] for s in doc["paths"][0]["steps"]] == ["a"] and doc["paths"][0]["end"] == {"s": 2}
    assert doc["paths"][0]["probability"]["value"] == 0.7
    r = cli("explain", out, "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["critical_states"] == doc["critical_states"]
    moved = tmp_path / "moved.prism"
    prism.rename(moved)
    r = cli("explain", out)
    assert r.exit_code == 2 and "no .prism model" in r.output
    assert cli("explain", out, "--model", moved).exit_code == 0
