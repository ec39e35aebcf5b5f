"""PRISM accepts the files `twinguard generate` writes and gives the numbers `twinguard verify`
gives on them (issue 14, item 19).

For each small bundled scenario (estimated <= 100,000 states: today all of them) and a tiny one:
generate NAME.prism and NAME.props, run PRISM on the pair with the parameters set by ``-const`` to
the values the .props records in its ``// twinguard-setting:`` lines, and compare PRISM's Pmax and
Rmin with ``twinguard verify NAME.prism`` (which reads the same settings from the .props) to 1e-6
relative.

PRISM is not shipped with twinguard: set PRISM_BIN to its ``bin/prism`` (built from source, e.g.
with a PRISM checkout and ``make``); without it every test here is skipped with the reason."""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import pytest
from click.testing import CliRunner

from twinguard.generator import bundled_scenarios, load_scenario
from twinguard.generator.scenario import resolve_scenario_path
from twinguard.verifier.cli import main

from ..support import prism_skip_reason, scenario_toml, write_scenario

PRISM = os.environ.get("PRISM_BIN")
REASON = prism_skip_reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=REASON or "")

REL = 1e-6  # the brief: Pmax and Rmin to 1e-6 relative
SETTING = re.compile(r"^// twinguard-setting: (\S+) = (\S+)")
COMMAND = re.compile(r"^//   prism (?P<model>\S+) (?P<props>\S+) -const (?P<consts>\S+)$", re.M)
DEFAULT = re.compile(r"^const double (\w+); // twinguard-default: (\S+)$", re.M)
QUERY = re.compile(r'^"(?P<name>\w+)": (?P<query>.*=\? \[.*\]);$')
RESULT = re.compile(r'^Model checking: "(?P<name>\w+)":.*?^Result: (?P<value>\S+)', re.M | re.S)


def run(*args) -> str:
    result = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code in (0, 1, 3), result.output  # verify: holds / violated / inconclusive
    return result.output


def generate(scenario, folder: Path) -> tuple[Path, Path]:
    run("generate", scenario, "-o", folder)
    (prism,) = folder.glob("*.prism")
    return prism, prism.with_suffix(".props")


def props_content(props: Path) -> tuple[dict[str, str], dict[str, str], list[str]]:
    """The settings, the named queries and the other non-comment lines of a generated .props."""
    settings, queries, other = {}, {}, []
    for line in props.read_text().splitlines():
        if m := SETTING.match(line):
            settings[m.group(1)] = m.group(2)
        elif m := QUERY.match(line):
            queries[m.group("name")] = m.group("query")
        elif line.strip() and not line.startswith("//"):
            other.append(line)
    return settings, queries, other


def prism(model: Path, props: Path, settings: dict[str, str]) -> str:
    """PRISM on the pair, its default engine; -epsilon tighter than its default 1e-6 so that the
    comparison measures agreement, not PRISM's stopping criterion."""
    cmd = [PRISM, str(model), str(props), "-epsilon", "1e-10"]
    if settings:
        cmd += ["-const", ",".join(f"{k}={v}" for k, v in settings.items())]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=model.parent)
    out = p.stdout + p.stderr
    assert p.returncode == 0 and "Error" not in out, f"PRISM rejected {model.name} / {props.name}:\n{out[-4000:]}"
    return out


def compare(prism_out: str, report: dict, queries: dict[str, str]) -> None:
    found = {m.group("name"): float(m.group("value")) for m in RESULT.finditer(prism_out)}
    assert set(found) == set(queries) == {"max_safety", "min_cost"}, (found, queries)
    states = re.search(r"^States:\s+(\d+)", prism_out, re.M)
    assert states and int(states.group(1)) == report["model"]["states"]
    for name in queries:
        ours = report["results"][name]
        assert found[name] == pytest.approx(ours["value"], rel=REL), (name, found[name], ours)


SMALL = 100_000  # estimated states: PRISM and verify take a few seconds each
CASES = [n for n in bundled_scenarios() if load_scenario(resolve_scenario_path(n)).estimated_states <= SMALL]
CASES += ["tiny"]


def test_cases_cover_both_templates():
    assert {"uav_delivery", "collision_avoidance"} <= set(CASES)


@pytest.mark.parametrize("name", CASES)
def test_prism_accepts_generated_files_and_agrees_with_verify(name, tmp_path):
    scenario = name
    if name == "tiny":  # a 3 x 3 grid with its own threshold and priors
        scenario = write_scenario(tmp_path, name="tiny", threshold=0.8, prior_gen=(2, 12), prior_agg=(3, 9))
    model, props = generate(scenario, tmp_path / "gen")
    settings, queries, other = props_content(props)
    # only =? queries and the threshold constant: nothing PRISM or Storm rejects
    assert [re.sub(r"= \S+;$", "= P;", x) for x in other] == ["const double threshold = P;"], other
    assert set(queries) == {"max_safety", "min_cost"}
    # the settings are the model's parameters and the costs have defaults: together the model's
    # undefined constants, no more, no fewer -- and the header's PRISM command line gives them all
    text = model.read_text()
    costs = dict(DEFAULT.findall(text))
    undefined = re.findall(r"^const double (\w+);", text, re.M)
    assert sorted({**settings, **costs}) == sorted(undefined) and settings and "failure_cost" in costs
    command = COMMAND.search(props.read_text())
    assert command and (command["model"], command["props"]) == (model.name, props.name)
    given = dict(kv.split("=") for kv in command["consts"].split(","))
    assert given == {**settings, **costs}

    report = json.loads(run("verify", model, "--json", "--no-html", "--out", tmp_path / "out"))
    assert {k: e["value"] for k, e in report["estimates"].items()} == {k: float(v) for k, v in settings.items()}
    threshold = float(other[0].split("=")[1].rstrip(";"))
    assert report["threshold"] == threshold

    out = prism(model, props, given)
    compare(out, report, queries)
    shown = re.search(r"^Property constants: threshold=(\S+)", out, re.M)
    assert shown and float(shown.group(1)) == pytest.approx(threshold)


def test_prism_rejects_what_it_should(tmp_path):
    """The comparison above can fail: PRISM reports an error (exit code != 0) on Storm's bound
    syntax in a .props, the form the generator no longer writes."""
    model, props = generate("uav_delivery", tmp_path / "gen")
    bad = tmp_path / "bad.props"
    bad.write_text('Pmax>=0.9 [ !"crash" U "goal" ];\n')
    settings, _, _ = props_content(props)
    settings.update(DEFAULT.findall(model.read_text()))
    p = subprocess.run(
        [PRISM, str(model), str(bad), "-const", ",".join(f"{k}={v}" for k, v in settings.items())],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode != 0 or "Error:" in p.stdout + p.stderr, p.stdout[-2000:]


SWEEP = re.compile(r"^Model constants: [^\n]*\bfailure_cost=(?P<cost>[^,\s]+).*?^Result: (?P<value>\S+)", re.M | re.S)


def test_a_prism_sweep_over_the_failure_cost_needs_no_edit(tmp_path):
    """Issue 24, item 17: ``prism -const ...,failure_cost=A:STEP:B`` on the generated files as they
    are gives, at each value, the minimum cost of the scenario written with that failure cost."""
    toml = tmp_path / "base.toml"
    toml.write_text(scenario_toml(name="base", failure_cost=100, width=3, height=3, failure_level=3, no_fly=((1, 1),)))
    model, props = generate(toml, tmp_path / "gen")
    consts = COMMAND.search(props.read_text())["consts"]
    swept = re.sub(r"failure_cost=[^,]+", "failure_cost=0:350:700", consts)
    cmd = [PRISM, str(model), "-pf", 'R{"cost"}min=? [ F "done" ]', "-epsilon", "1e-10", "-const", swept]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=model.parent)
    assert p.returncode == 0 and "Error" not in p.stdout, p.stdout[-3000:]
    found = {float(m["cost"]): float(m["value"]) for m in SWEEP.finditer(p.stdout)}
    assert sorted(found) == [0.0, 350.0, 700.0]
    settings, _, _ = props_content(props)
    for cost, value in found.items():
        s = tmp_path / f"s{int(cost)}.toml"
        s.write_text(
            scenario_toml(name="s", failure_cost=int(cost), width=3, height=3, failure_level=3, no_fly=((1, 1),))
        )
        q = [a for k, v in settings.items() for a in (f"--{k.replace('_', '-')}", v)]
        report = json.loads(run("verify", s, *q, "--json", "--no-html", "--out", tmp_path / f"out{int(cost)}"))
        assert value == pytest.approx(report["results"]["min_cost"]["value"], rel=REL), cost
