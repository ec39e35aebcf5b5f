"""Sweeps: every configuration's campaign on a local Dask cluster is the campaign a sequential run
of its scenario copy gives; a re-run resumes without flying; values are validated like the
scenario file."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.support import DASK_CLUSTERS
from twinguard.generator import load_scenario
from twinguard.verifier.core.runs import json_safe

pytestmark = DASK_CLUSTERS

RUNS = 3


def twinguard(*args):
    return subprocess.run(
        [sys.executable, "-m", "twinguard", *map(str, args)], capture_output=True, text=True, timeout=900
    )


@pytest.fixture(scope="module")
def swept(small, tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "sweep"
    args = (
        "sweep",
        small,
        "--set",
        "failure.cost=100,400",
        "--set",
        "parameters.q_agg.true=0.5",
        "--runs",
        RUNS,
        "--workers",
        2,
        "--out",
        out,
    )
    first = twinguard(*args)
    return {"out": out, "args": args, "first": first}


def test_every_configuration_is_its_sequential_campaign(swept, tmp_path):
    from twinguard.verifier.monitor import MissionModel, MonitorOptions
    from twinguard.verifier.monitor.series import fly_campaign as campaign

    first, out = swept["first"], swept["out"]
    assert first.returncode in (0, 1, 5), first.stderr
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["schema"] == "twinguard.sweep/1"
    assert [a["field"] for a in doc["axes"]] == ["failure.cost", "parameters.q_agg.true"]
    assert [c["values"] for c in doc["configurations"]] == [
        {"failure.cost": 100, "parameters.q_agg.true": 0.5},
        {"failure.cost": 400, "parameters.q_agg.true": 0.5},
    ]
    for c in doc["configurations"]:
        s = load_scenario(out / c["scenario"])
        assert s.failure_cost == c["values"]["failure.cost"]
        assert s.parameters["q_agg"].true_value == c["values"]["parameters.q_agg.true"]
        ref = tmp_path / c["folder"]
        mm = MissionModel(s, ref)
        reference = campaign(mm, MonitorOptions(seed=0).resolve(s, mm.parameters), RUNS, 0, ref)
        got = (out / c["folder"] / "campaign.json").read_text()
        assert got == json.dumps(json_safe(reference), indent=2) + "\n", c["folder"]
        assert c["statistics"]["crash_rate"] == reference["crash_rate"]
    # the configurations differ: the failure cost is priced into the expected cost
    costs = {
        c["values"]["failure.cost"]: c["statistics"]["initial_expected_cost"]["mean"] for c in doc["configurations"]
    }
    assert costs[400] > costs[100]


def test_a_rerun_resumes_without_flying(swept):
    out = swept["out"]
    before = (out / "sweep.json").read_bytes()
    again = twinguard(*swept["args"][:-4], "--workers", 0, "--out", out)
    assert again.returncode == swept["first"].returncode, again.stderr
    assert (out / "sweep.json").read_bytes() == before
    for c in json.loads(before)["configurations"]:
        assert json.loads((out / c["folder"] / "timings.json").read_text())["last_run"]["missions_flown"] == 0


def test_swept_values_are_validated_like_the_scenario(small, tmp_path):
    r = twinguard(
        "sweep", small, "--set", "damage.failure_level=3,99", "--runs", 1, "--workers", 0, "--out", tmp_path / "s"
    )
    assert r.returncode == 2
    # the value named by its --set, not by the line of the generated copy (issue 24, item 12)
    assert "error: --set damage.failure_level=99: field 'damage.failure_level': must be <= 8" in r.stderr
    assert ".toml:" not in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "s").exists()  # every value checked before anything is written


def test_an_option_cannot_fix_a_swept_field(small, tmp_path):
    r = twinguard(
        "sweep",
        small,
        "--set",
        "verify.threshold=0.8,0.9",
        "--threshold",
        "0.85",
        "--runs",
        1,
        "--workers",
        0,
        "--out",
        tmp_path / "s",
    )
    assert r.returncode == 2
    assert "--threshold fixes the field --set verify.threshold sweeps" in r.stderr


def test_reports_of_the_sweep_and_its_campaigns(swept):
    """The sweep wrote report.html with its figures; `twinguard report` renders the sweep folder and
    any configuration's campaign folder again, byte for byte."""
    out = swept["out"]
    doc = json.loads((out / "sweep.json").read_text())
    page = (out / "report.html").read_text()
    for name in ("cost_reduction_percent", "manoeuvre_cost_reduction_percent", "goal_rate", "crash_rate", "step-time"):
        assert (out / "figures" / f"sweep-failure-cost-{name}.svg").is_file(), name
        assert f"sweep-failure-cost-{name}.svg" in page
    assert "not drawn" not in page
    campaign = out / doc["configurations"][0]["folder"]
    for folder in (out, campaign):
        r = twinguard("report", folder)
        assert r.returncode == 0, r.stderr
        first = {p: p.read_bytes() for p in [folder / "report.html", *sorted((folder / "figures").glob("*.svg"))]}
        assert twinguard("report", folder).returncode == 0
        assert {p: p.read_bytes() for p in first} == first
    page = (campaign / "report.html").read_text()
    for fid in ("reductions", "outcomes", "errors", "switches", "convergence"):
        assert f"figures/campaign-{fid}.svg" in page, fid
    assert "not drawn" not in page
