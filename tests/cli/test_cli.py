"""The twinguard command line, end to end with the real Storm."""

import json
import re
from pathlib import Path

import pytest
from click.testing import CliRunner

from tests.support import one_worker, valid, write_scenario
from twinguard.reports.markdown import md_text
from twinguard.verifier.cli import main

pytestmark = one_worker(__name__)

DATA = Path(__file__).parent.parent / "data"
REPORT_KEYS = {
    "schema",
    "model",
    "estimates",
    "threshold",
    "results",
    "verdict",
    "scheduler",
    "timings",
    "versions",
    "certificate",
}


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("default")
    result = run("verify", "--out", out)
    return result, out


def test_default_verify_writes_a_complete_report(default_run):
    result, out = default_run
    report = valid(out / "report.json")
    assert REPORT_KEYS <= set(report)
    assert report["schema"] == "twinguard.safety-report/1"
    m = report["model"]
    assert m["states"] > 10000 and m["parameters"] == ["q_gen", "q_agg"]
    for name in ("q_gen", "q_agg"):
        e = report["estimates"][name]
        assert e["estimator"] == "cvar" and e["alpha"] == 0.25
        assert set(e) >= {"value", "estimator", "alpha", "prior", "posterior"}
    assert report["estimates"]["q_gen"]["value"] == pytest.approx(0.057708, abs=1e-6)
    for key in ("max_safety", "min_cost", "scheduler_safety", "scheduler_cost"):
        b = report["results"][key]
        assert b["lower"] <= b["value"] <= b["upper"]
    assert report["certificate"]["ok"] is True
    assert set(report["timings"]) >= {"build", "instantiate", "check", "certify"}
    assert report["versions"]["stormpy"] == "2.0.0"
    # exit code follows the verdict, and the verdict follows the bounds
    codes = {"holds": 0, "violated": 1, "inconclusive": 3}
    assert result.exit_code == codes[report["verdict"]]
    p, s = report["threshold"], report["results"]["scheduler_safety"]
    assert report["verdict"] == ("holds" if s["lower"] >= p else "violated" if s["upper"] < p else "inconclusive")
    assert (out / "report.md").read_text().startswith("# twinguard safety report")
    assert md_text(report["verdict_line"]) in (out / "report.md").read_text()


def test_default_verify_stdout_is_the_summary_only(default_run):
    result, _ = default_run
    assert result.stdout.startswith("Verdict: ")  # stage lines go to stderr
    assert "ERROR" not in result.output and "WARN" not in result.output


def test_scheduler_export(default_run):
    _, out = default_run
    report = json.loads((out / "report.json").read_text())
    doc = valid(Path(report["scheduler"]["path"]))
    assert doc["schema"] == "twinguard.scheduler/1"
    assert doc["variables"] == ["x", "y", "k", "z1", "z2", "pending", "action"]
    actions = {row[-1] for row in doc["states"]}
    assert actions <= {f"{m}_{d}" for m in ("gentle", "aggressive") for d in ("north", "south", "east", "west")} | {
        "wear",
        "stop",
    }
    init = doc["states"][doc["initial_state"]]
    assert init[:6] == [0, 0, 0, 2, 2, 0]
    assert report["scheduler"]["summary"]["reachable_states"] == len(doc["states"])


def test_json_output_and_violated_exit_code(tmp_path):
    result = run("verify", "--threshold", "0.999", "--json", "--out", tmp_path)
    report = json.loads(result.stdout)
    assert report["verdict"] == "violated" and result.exit_code == 1
    assert report["threshold"] == 0.999


def test_inconclusive_when_bounds_straddle_the_threshold(tmp_path):
    first = json.loads(run("verify", DATA / "ring.prism", "--precision", "0.1", "--json", "--out", tmp_path).stdout)
    s = first["results"]["scheduler_safety"]
    assert s["lower"] < s["upper"], "the fixture must leave a gap between the bounds"
    middle = (s["lower"] + s["upper"]) / 2
    result = run("verify", DATA / "ring.prism", "--precision", "0.1", "--threshold", repr(middle), "--out", tmp_path)
    assert result.exit_code == 3, result.output
    assert result.stdout.startswith("Verdict: INCONCLUSIVE")
    # at high precision the same question is decided
    assert run("verify", DATA / "ring.prism", "--threshold", repr(middle), "--out", tmp_path).exit_code in (0, 1)


def test_estimators_and_fixed_values(tmp_path):
    scen = write_scenario(tmp_path, width=3, height=2, targets=((2, 1),))
    values = {}
    for est in ("cvar", "var", "map", "mean", "worst"):
        report = json.loads(
            run("verify", scen, "--estimator", est, "--json", "--no-html", "--out", tmp_path / est).stdout
        )
        values[est] = report["estimates"]["q_gen"]["value"]
    assert values["cvar"] >= values["var"] and values["cvar"] >= values["mean"]
    assert values["worst"] >= values["var"]
    report = json.loads(
        run(
            "verify", scen, "--q-gen", "0.01", "--q-agg", "0.02", "--json", "--no-html", "--out", tmp_path / "fixed"
        ).stdout
    )
    assert report["estimates"]["q_gen"] == {**report["estimates"]["q_gen"], "value": 0.01, "estimator": "fixed"}


@pytest.mark.parametrize(
    "args,fragment",
    [
        (["verify", "--q-gen", "1.5"], "1.5"),
        (["verify", "--estimator", "guess"], "guess"),
        (["verify", "--alpha", "0"], "alpha"),
        (["verify", "--param", "q_x=0.1"], "q_x is not a parameter"),
        (["verify", "--param", "q_gen"], "NAME=VALUE"),
        (["verify", "--const", "N=3"], "--const is for PRISM files"),
    ],
)
def test_bad_options_exit_2(tmp_path, args, fragment):
    result = CliRunner().invoke(main, args + ["--out", str(tmp_path)])
    assert result.exit_code == 2, result.output
    assert fragment in result.output
    assert "Traceback" not in result.output


def test_fixed_estimator_needs_values(tmp_path):
    result = CliRunner().invoke(main, ["verify", "--estimator", "fixed", "--out", str(tmp_path)])
    assert result.exit_code == 2 and "needs a value for q_gen" in result.output


def test_prism_syntax_error_is_file_line_col(tmp_path):
    result = CliRunner().invoke(main, ["inspect", str(DATA / "syntax_error.prism")])
    assert result.exit_code == 2
    assert re.search(r"syntax_error\.prism:4:\d+: syntax error", result.output), result.output
    result = CliRunner().invoke(main, ["verify", str(DATA / "syntax_error.prism"), "--out", str(tmp_path)])
    assert result.exit_code == 2 and "syntax_error.prism:4:" in result.output


def test_unknown_variable_names_it_and_its_line():
    result = CliRunner().invoke(main, ["inspect", str(DATA / "unknown_var.prism")])
    assert result.exit_code == 2
    assert "unknown_var.prism:4:" in result.output and "'t'" in result.output


def test_probabilities_not_summing_to_one_are_rejected(tmp_path):
    result = CliRunner().invoke(
        main, ["verify", str(DATA / "bad_sum.prism"), "--property", "Pmax=? [F s=1]", "--out", str(tmp_path)]
    )
    assert result.exit_code == 2
    assert "bad_sum.prism:4: " in result.output and "sum to 9/10" in result.output and "[go]" in result.output


def test_user_prism_model_with_constants_and_properties(tmp_path):
    result = run(
        "verify",
        DATA / "open_const.prism",
        "--const",
        "N=4",
        "--param",
        "p=0.5",
        "--json",
        "--property",
        "Pmax=? [F s=4]",
        "--property",
        "P>=0.99 [F \"goal\"]",
        "--out",
        tmp_path,
    )
    report = json.loads(result.stdout)
    props = {p["property"]: p for p in report["properties"]}
    assert props["Pmax=? [F s=4]"]["value"] == pytest.approx(1.0)
    # P>=0.99 without min/max is about every scheduler: always-"go" never fails, always-"back" succeeds
    assert props['P>=0.99 [F "goal"]']["checked"].startswith("Pmin=?")
    # min cost: "go" costs 1 but may fall back to 0; "back" costs 3 and finishes w.p. 1/2 per step
    assert report["results"]["min_cost"]["value"] > 0
    assert report["certificate"]["ok"]


def test_missing_structural_constant(tmp_path):
    result = CliRunner().invoke(main, ["verify", str(DATA / "open_const.prism"), "--out", str(tmp_path)])
    assert result.exit_code == 2 and "N" in result.output and "--const" in result.output


def test_inspect_text_and_json(tmp_path):
    result = run("generate", "uav_delivery", "-o", tmp_path)
    assert result.exit_code == 0
    prism = tmp_path / "uav_delivery.prism"
    assert prism.exists() and (tmp_path / "uav_delivery.props").exists()
    text = run("inspect", DATA / "open_const.prism", "--const", "N=3").output
    assert "N : int = 3" in text and "p : rational undefined" in text
    assert "parameters: p" in text and "s : [0..3] init 0" in text  # --const applied to the range
    assert '"goal" = (s = N)' in text and "reward structures: cost" in text
    assert "built parametric MDP: 4 states" in text
    d = valid(json.loads(run("inspect", DATA / "open_const.prism", "--const", "N=3", "--json").stdout))
    assert d["parameters"] == ["p"] and d["size"]["states"] == 4
    assert [v["name"] for v in d["modules"][0]["variables"]] == ["s"]


def test_generated_props_parse_and_verify(tmp_path):
    scen = write_scenario(tmp_path, width=3, height=2, targets=((2, 1),))
    run("generate", scen, "-o", tmp_path)
    props = [
        l.split(":", 1)[1].strip().rstrip(";")
        for l in (tmp_path / "tiny.props").read_text().splitlines()
        if l.startswith('"')
    ]
    args = [
        "verify",
        tmp_path / "tiny.prism",
        "--param",
        "q_gen=0.05",
        "--param",
        "q_agg=0.1",
        "--json",
        "--out",
        tmp_path / "o",
    ]
    for p in props:
        args += ["--property", p]
    report = json.loads(run(*args).stdout)
    by = {p["property"]: p for p in report["properties"]}
    assert by[props[0]]["value"] == pytest.approx(report["results"]["max_safety"]["value"], rel=1e-6)
    assert by[props[1]]["value"] == pytest.approx(report["results"]["min_cost"]["value"], rel=1e-6)


def test_parametric_user_model_outside_a_distribution_is_rejected(tmp_path):
    ok = CliRunner().invoke(
        main, ["verify", str(DATA / "pneg.prism"), "--param", "p=0.3", "--threshold", "0.5", "--out", str(tmp_path)]
    )
    assert ok.exit_code == 0, ok.output
    bad = CliRunner().invoke(main, ["verify", str(DATA / "pneg.prism"), "--param", "p=0.7", "--out", str(tmp_path)])
    assert bad.exit_code == 2
    # the values are substituted before the build: Storm refuses the negative branch, and the line is found
    assert "not a distribution" in bad.output and "p=0.7" in bad.output and "pneg.prism:5:" in bad.output
    assert "(1 - (2 * p))" in bad.output


def test_update_outside_a_variable_range_is_rejected(tmp_path):
    r = CliRunner().invoke(main, ["verify", str(DATA / "out_of_range.prism"), "--out", str(tmp_path)])
    assert r.exit_code == 2, r.output
    assert "out_of_range.prism" in r.output and "Traceback" not in r.output


@pytest.mark.parametrize(
    "prop,checked,verdict",
    [
        ('"p1": Pmin>=0.5 [ F "goal" ]', 'Pmin=? [F "goal"]', "violated"),
        ("Pmax>=1/2 [ F s=30 ]", "Pmax=? [F (s = 30)]", "violated"),
        ('P<=0.001 [ F "goal" ]', 'Pmax=? [F "goal"]', "holds"),
    ],
)
def test_bounded_properties_get_their_verdict(tmp_path, prop, checked, verdict):
    r = CliRunner().invoke(
        main,
        ["verify", str(DATA / "ring.prism"), "--threshold", "0", "--property", prop, "--json", "--out", str(tmp_path)],
    )
    report = json.loads(r.stdout)
    (p,) = report["properties"]
    assert p["checked"] == checked and p["verdict"] == verdict
    # the exit code is the worst of the safety verdict (holds at threshold 0) and the property's
    assert report["safety_verdict"] == "holds" and report["properties_verdict"] == verdict
    assert report["verdict"] == verdict and r.exit_code == {"holds": 0, "violated": 1}[verdict]
    # the headline answers the safety question alone; the property has its own line
    assert report["verdict_line"].startswith("Verdict: HOLDS") and prop not in report["verdict_line"]
    if verdict == "violated":
        assert report["properties_line"].startswith("Properties: VIOLATED")


@pytest.mark.parametrize("prop", ['"goal"', 'multi(Pmax=? [F "goal"], Pmax=? [F "crash"])', "Pmax>=. [F s=1]"])
def test_non_numerical_properties_are_refused(tmp_path, prop):
    r = CliRunner().invoke(main, ["verify", str(DATA / "ring.prism"), "--property", prop, "--out", str(tmp_path)])
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output and "internal error" not in r.output


def test_unwritable_output_folder_is_bad_input(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    r = CliRunner().invoke(main, ["verify", str(DATA / "ring.prism"), "--out", str(blocker / "x")])
    assert r.exit_code == 2 and "internal error" not in r.output


def test_binary_prism_file_is_bad_input(tmp_path):
    f = tmp_path / "bin.prism"
    f.write_bytes(b"\xff\xfe garbage")
    r = CliRunner().invoke(main, ["inspect", str(f)])
    assert r.exit_code == 2 and "cannot read" in r.output


def test_bad_constant_value_is_bad_input(tmp_path):
    r = CliRunner().invoke(
        main, ["verify", str(DATA / "open_const.prism"), "--const", "N=-1", "--param", "p=0.5", "--out", str(tmp_path)]
    )
    assert r.exit_code == 2, r.output


def test_mistyped_label_option_is_an_error(tmp_path):
    r = CliRunner().invoke(
        main,
        [
            "verify",
            str(DATA / "ring.prism"),
            "--goal-label",
            "nope",
            "--property",
            'Pmax=? [F "goal"]',
            "--out",
            str(tmp_path),
        ],
    )
    assert r.exit_code == 2 and 'no label "nope"' in r.output


def test_scenario_with_expression_property(tmp_path):
    scen = write_scenario(tmp_path, width=3, height=2, targets=((2, 1),))
    r = CliRunner().invoke(
        main, ["verify", str(scen), "--property", "Pmax=? [F k=1]", "--json", "--out", str(tmp_path / "o")]
    )
    assert r.exit_code in (0, 1), r.output
    assert json.loads(r.stdout)["properties"][0]["value"] > 0.5
