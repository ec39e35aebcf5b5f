"""Issue 14, a newcomer's first hour, through the command line: defaults that work (a default
seed, bundled names before folders), errors before work and no folders left by failed runs,
conflicting values refused, help and versions that say everything, inspect for scenarios and
with readable output, the same options on every command, a README that matches the commands."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from tests.support import write_scenario
from twinguard.generator import write_model
from twinguard.generator.scenario import load_scenario
from twinguard.verifier.cli import main

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"
README = (ROOT / "README.md").read_text()


def run(*args, **kw):
    return CliRunner().invoke(main, [str(a) for a in args], **kw)


def one_error(r) -> str:
    """The ``error: ...`` line of a refused command (and nothing that looks like a traceback)."""
    assert "Traceback" not in r.output and "internal error" not in r.output, r.output
    errors = [line for line in r.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, r.output
    return errors[0]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_scenario(tmp_path_factory.mktemp("newcomer"), name="tiny", true_gen=0.05, true_agg=0.1)


@pytest.fixture(scope="module")
def bare_prism(tmp_path_factory):
    """uav_delivery.prism alone: a PRISM file without the NAME.props (no priors, no settings)."""
    folder = tmp_path_factory.mktemp("bare")
    prism, props = write_model(load_scenario(ROOT / "models" / "uav_delivery.toml"), folder)
    props.unlink()
    return prism


# ---------------------------------------------------------------------------------------------
# item 1: a default seed


def test_a_simulated_mission_runs_without_a_seed_and_logs_it(tiny, tmp_path):
    r = run("monitor", tiny, "--steps", "2", "--threshold", "0", "--no-html", "-o", tmp_path / "m")
    assert r.exit_code == 6, r.output  # unfinished (cut by --steps), no alert
    assert "seed 0 (the default" in r.stderr
    header = json.loads((tmp_path / "m" / "mission.jsonl").read_text().splitlines()[0])
    assert header["settings"]["seed"] == 0 and header["settings"]["source"] == "simulation"
    assert "(seed 0;" in r.stdout


def test_the_readme_monitor_example_of_a_bundled_name_runs(tmp_path):
    assert "twinguard monitor paper_cvar " in README
    r = run("monitor", "paper_cvar", "--steps", "1", "--no-html", "-o", tmp_path / "m")
    assert r.exit_code in (5, 6), r.output  # cut after one step (an alert would make it 5)
    assert "seed 0" in r.stderr


# ---------------------------------------------------------------------------------------------
# item 2: a bundled name wins over a folder of that name


def test_a_bundled_name_wins_over_a_folder_in_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = run("generate", "uav_delivery", "-o", "uav_delivery")
    assert r.exit_code == 0 and (tmp_path / "uav_delivery" / "uav_delivery.prism").is_file()
    r = run("generate", "paper_map", "-o", "out")  # a bare name: the bundled scenario
    assert r.exit_code == 0, r.output
    # the default scenario too: it loads (then --from-state is refused before any build)
    r = run("verify", "--from-state", "nosuch=1", "--no-html")
    assert "nosuch is not a variable" in one_error(r) and r.exit_code == 2
    # a path is a path: the folder is not a scenario file
    r = run("verify", "./uav_delivery")
    assert "this is a folder, not a scenario file" in one_error(r)


def test_a_toml_path_is_that_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    text = (ROOT / "models" / "paper_map.toml").read_text().replace('name = "paper_map"', 'name = "mine"')
    Path("uav_delivery.toml").write_text(text)  # a file named like a bundled scenario, given as a file
    r = run("generate", "uav_delivery.toml", "-o", "gen", "--json")
    assert r.exit_code == 0, r.output and json.loads(r.stdout)["scenario"] == "mine"
    r = run("generate", "./uav_delivery.toml", "-o", "gen2", "--json")
    assert json.loads(r.stdout)["scenario"] == "mine"


# ---------------------------------------------------------------------------------------------
# items 4 and 5: a PRISM file has no priors; options checked first, no folders left behind


def test_a_prism_file_without_values_says_it_has_no_priors_and_how_to_give_them(bare_prism, tmp_path):
    r = run("verify", bare_prism, "-o", tmp_path / "out")
    msg = one_error(r)
    assert r.exit_code == 2 and "has no priors" in msg and "fixed" not in msg
    assert "--q-gen" in msg and "--param q_gen=" in msg and "--posterior" in msg
    assert not (tmp_path / "out").exists()


def test_bad_options_are_refused_before_the_build(tmp_path):
    """Off a terminal each stage is a line on stderr: a refused option never reaches `building`."""
    out = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-m", "twinguard", "verify", "--from-state", "x=99", "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert r.returncode == 2 and "x=99 is outside the range of x [0..9]" in r.stderr
    assert "building" not in r.stderr and r.stderr.strip().startswith("error: "), r.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    "args, fragment",
    [
        (("--goal-label", "gaol"), "the model has no label \"gaol\""),
        (("--reward", "price"), "no reward structure \"price\""),
        (("--from-state", "w=1"), "w is not a variable of the model"),
        (("--param", "q_x=0.1"), "q_x is not a parameter"),
    ],
)
def test_option_mistakes_leave_no_run_folder(tiny, tmp_path, args, fragment):
    r = run("verify", tiny, *args, "-o", tmp_path / "out")
    assert r.exit_code == 2 and fragment in one_error(r)
    assert not (tmp_path / "out").exists()


def test_a_run_that_fails_after_the_build_removes_the_folder_it_created(tiny, tmp_path):
    r = run("verify", tiny, "--property", 'Pmax=? [F "gaol"]', "-o", tmp_path / "out")
    assert r.exit_code == 2 and "gaol" in one_error(r)
    assert not (tmp_path / "out").exists()
    (tmp_path / "mine").mkdir()  # a folder that was there stays
    r = run("verify", tiny, "--property", 'Pmax=? [F "gaol"]', "-o", tmp_path / "mine")
    assert r.exit_code == 2 and (tmp_path / "mine").is_dir()


def test_a_monitor_refused_before_the_build_leaves_no_folder(tiny, tmp_path):
    stream = tmp_path / "obs.jsonl"
    stream.write_text("")
    r = run("monitor", tiny, "--sensing", "strain", "--observations", stream, "-o", tmp_path / "m")
    assert r.exit_code == 2 and "--sensing strain" in one_error(r)
    assert not (tmp_path / "m").exists()


# ---------------------------------------------------------------------------------------------
# item 9: conflicting values; predict into another scenario's mission


@pytest.mark.parametrize("command", ["verify", "predict"])
def test_conflicting_values_are_refused(tiny, tmp_path, command):
    r = run(command, tiny, "--q-gen", "0.1", "--param", "q_gen=0.2", "-o", tmp_path / "out")
    assert r.exit_code == 2 and "--q-gen 0.1 and --param q_gen=0.2 disagree" in one_error(r)
    r = run(command, tiny, "--param", "q_gen=0.1", "--param", "q_gen=0.3", "-o", tmp_path / "out")
    assert r.exit_code == 2 and "given twice with different values" in one_error(r)
    assert not (tmp_path / "out").exists()


def test_monitor_refuses_conflicting_true_values(tiny, tmp_path):
    r = run("monitor", tiny, "--true-q-gen", "0.1", "--true-param", "q_gen=0.2", "-o", tmp_path / "m")
    assert r.exit_code == 2 and "--true-q-gen 0.1 and --true-param q_gen=0.2 disagree" in one_error(r)


def test_predict_goes_only_into_a_mission_of_its_own_scenario(tiny, tmp_path):
    mission = tmp_path / "mission"
    r = run("monitor", tiny, "--steps", "1", "--no-html", "-o", mission)
    assert r.exit_code in (5, 6), r.output
    r = run("predict", "paper_map", "--horizon", "2", "-o", mission)
    msg = one_error(r)
    assert r.exit_code == 2 and "holds a mission of the scenario 'tiny'" in msg and "paper_map" in msg
    assert not (mission / "prediction.json").exists()
    r = run("predict", tiny, "--horizon", "2", "-o", mission, "--json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["schema"] == "twinguard.prediction/1" and (mission / "prediction.json").is_file()


# ---------------------------------------------------------------------------------------------
# item 12: versions, scenarios, help


def test_version_names_storm_and_the_libraries():
    r = run("--version")
    assert r.exit_code == 0
    lines = r.output.splitlines()
    assert re.fullmatch(r"twinguard \S+", lines[0])
    assert re.search(r"stormpy\s+2\.0\.0 \(Storm \d+\.\d+", r.output)
    for lib in ("numpy", "scipy", "pgmpy", "dask"):
        assert re.search(rf"^\s+{lib}\s+\d+\.\d+", r.output, re.M), lib


def test_scenarios_show_their_descriptions_and_json():
    r = run("scenarios")
    assert r.exit_code == 0
    for name in ("uav_delivery", "paper_cvar", "paper_map", "collision_avoidance"):
        s = load_scenario(ROOT / "models" / f"{name}.toml")
        assert any(line.startswith(name) and s.description in line for line in r.output.splitlines())
    rows = json.loads(run("scenarios", "--json").output)
    assert {r["name"] for r in rows} >= {"uav_delivery", "paper_cvar"} and all(r["description"] for r in rows)


def test_top_level_help_is_not_cut_short():
    r = run("--help", terminal_width=80)
    commands = r.output.split("Commands:", 1)[1]
    assert r.exit_code == 0 and "..." not in commands
    assert "under the current policy" in r.output  # predict's summary, whole


def test_verify_help_explains_every_option_and_default():
    text = " ".join(run("verify", "--help", terminal_width=200).output.split())
    for opt in (
        "--goal-label LABEL Label of the goal states",
        "--crash-label LABEL Label of the crash states",
        "--reward NAME Reward structure of the cost",
    ):
        assert opt in text, opt
    assert "[default: the scenario's [verify] threshold" in text and "else 0.99]" in text
    assert "[default: the scenario's [verify] estimator" in text
    assert "else 0.25" in text and "else 0.01" in text
    assert "[default: penalty]" in text


# ---------------------------------------------------------------------------------------------
# item 13: inspect


def test_inspect_takes_a_bundled_name_and_a_scenario_file(tiny):
    r = run("inspect", "uav_delivery", "--no-build")
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith("uav_delivery.prism: MDP (rendered from the scenario")
    assert '"goal" = goal' in r.stdout and len(max(r.stdout.splitlines(), key=len)) < 200  # labels as written
    r = run("inspect", tiny, "--json")
    assert r.exit_code == 0 and "this is a scenario file" not in r.stdout
    d = json.loads(r.stdout)
    assert d["schema"] == "twinguard.inspect/1" and d["scenario"] == str(tiny) and d["size"]["states"] > 0
    r = run("inspect", tiny, "--no-build")
    assert "is a scenario file" in r.stderr


def test_inspect_applies_const_to_ranges_and_writes_numbers_plainly(tmp_path):
    path = tmp_path / "c.prism"
    path.write_text(
        (DATA / "open_const.prism")
        .read_text()
        .replace("const double p;", "const double p = 0.17;\nconst double r = 1/3;")
    )
    r = run("inspect", path, "--const", "N=3")
    assert r.exit_code == 0, r.output
    assert "s : [0..3] init 0" in r.stdout
    assert "p : rational = 0.17" in r.stdout and "0.1699" not in r.stdout
    assert "r : rational = 1/3 (~0.333333)" in r.stdout
    assert '"goal" = s = N' in r.stdout or '"goal" = (s = N)' in r.stdout  # the label as written


def test_a_parse_error_puts_the_line_and_its_caret_on_lines_of_their_own():
    r = run("inspect", DATA / "syntax_error.prism")
    assert r.exit_code == 2
    lines = r.stderr.rstrip("\n").splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("error: "))
    m = re.match(r"error: .*syntax_error\.prism:4:(\d+): syntax error: expecting .*", lines[head])
    assert m and "[go]" not in lines[head]
    source, caret = lines[head + 1], lines[head + 2]
    assert "[go] s=0 -> 0.5:(s'=1) + 0.5 (s'=2);" in source and caret.strip() == "^"
    # the caret stands under the column Storm names
    assert caret.index("^") - source.index("[go]") == int(m.group(1)) - 1 - 2


def test_verify_prints_states_and_numbers_plainly(tiny, tmp_path):
    r = run(
        "verify",
        tiny,
        "--from-state",
        "x=1,y=0",
        "--q-gen",
        "0.17",
        "--q-agg",
        "0.1",
        "--no-html",
        "-o",
        tmp_path / "v",
    )
    assert r.exit_code in (0, 1, 3), r.output
    assert "from state x=1,y=0,k=0,z1=0,z2=0,pending=0" in r.stdout
    assert "q_gen = 0.17 (fixed)" in r.stdout and "0.1699" not in r.stdout


# ---------------------------------------------------------------------------------------------
# item 14: the same options everywhere


def test_every_command_that_writes_takes_o_and_every_result_json():
    for command in ("generate", "verify", "monitor", "sensors", "predict"):
        text = run(command, "--help", terminal_width=200).output
        assert re.search(r"-o, --out", text), command
    for command in ("generate", "scenarios", "predict", "report", "verify", "monitor", "sensors", "inspect"):
        assert "--json" in run(command, "--help").output, command


def test_verify_and_predict_take_q_in_the_same_range(tiny, tmp_path):
    def q_lines(command):
        text = run(command, "--help", terminal_width=200).output
        return [" ".join(line.split()) for line in text.splitlines() if re.match(r"\s+--(q-gen|q-agg|param) ", line)]

    assert q_lines("verify") == q_lines("predict") and len(q_lines("verify")) == 3
    for command in ("verify", "predict"):
        r = run(command, tiny, "--q-gen", "1.5")
        assert r.exit_code == 2 and "1.5 is not in the range 0<=x<=1" in r.output
    r = run("predict", tiny, "--q-gen", "0", "-o", tmp_path / "p")  # a documented limit, said before any work
    assert "strictly inside (0, 1)" in one_error(r) and not (tmp_path / "p").exists()


def test_monitor_out_is_the_run_folder_and_log_stays(tiny, tmp_path):
    r = run("monitor", tiny, "--steps", "1", "--no-html", "-o", tmp_path / "m")
    assert (tmp_path / "m" / "mission.jsonl").is_file() and str(tmp_path / "m" / "mission.jsonl") in r.stdout
    r = run("monitor", tiny, "--steps", "1", "--no-html", "--log", tmp_path / "l" / "x.jsonl")
    assert (tmp_path / "l" / "x.jsonl").is_file()
    r = run("monitor", tiny, "--steps", "1", "-o", tmp_path / "a", "--log", tmp_path / "b" / "x.jsonl")
    assert r.exit_code == 2 and "is not in --out" in one_error(r)


def test_generate_and_report_print_json(tiny, tmp_path):
    r = run("generate", tiny, "-o", tmp_path / "g", "--json")
    doc = json.loads(r.stdout)
    assert Path(doc["prism"]).is_file() and Path(doc["props"]).is_file() and doc["scenario"] == "tiny"
    run("verify", tiny, "--no-html", "-o", tmp_path / "v")
    r = run("report", tmp_path / "v", "--no-html", "--json")
    doc = json.loads(r.stdout)
    assert doc["written"] and all(Path(p).is_file() for p in doc["written"])


# ---------------------------------------------------------------------------------------------
# item 17: the README is true


def _readme_files(mode: str) -> set[str]:
    row = re.search(rf"^\| `?{mode}`? \| (.*) \|$", README, re.M).group(1)
    return set(re.findall(r"`([\w.]+\.(?:json|md|html|prism|props))`", row))


@pytest.mark.parametrize("mode", ["penalty", "constrained"])
def test_the_readme_lists_the_files_verify_writes(tiny, tmp_path, mode):
    out = tmp_path / "v"
    r = run("verify", tiny, "--mode", mode, "--threshold", "0.5", "-o", out)
    assert r.exit_code in (0, 1, 3), r.output
    written = {p.name for p in out.iterdir() if not p.name.startswith(".") and p.is_file()}
    both = _readme_files("both") - {"NAME.prism", "NAME.props"} | {"tiny.prism", "tiny.props"}
    assert written == both | _readme_files(mode)
    assert list((out / "figures").glob("*.svg"))


def test_the_readme_states_the_setup_and_the_campaign_default():
    from twinguard.verifier.cli.studies import campaign

    runs = next(p for p in campaign.params if p.name == "runs")
    assert f"`--runs`, default {runs.default}" in README
    assert "python3.11 -m venv .venv" in README and "Python 3.11" in README
    assert "chromium" in README and "minutes" in README
    assert "verifier/cli/studies.py" in README
