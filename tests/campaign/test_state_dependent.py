"""Campaigns and sweeps on state-dependent damage (issue 17): a sweep over a banded scenario gives,
per configuration, the campaign that a sequential run of its scenario copy gives, with one posterior
per band in its statistics; a constrained campaign on a banded scenario flies on a local cluster as
it does in this process."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support import DASK_CLUSTERS, scenario_toml
from twinguard.generator import load_scenario
from twinguard.verifier.core.runs import json_safe

pytestmark = DASK_CLUSTERS

RUNS = 2
BANDED = (
    "[parameters.q_gen]\nbands = [[0, 1], [2, 3]]\n"
    "prior = [{ alpha = 2, beta = 20 }, { alpha = 2, beta = 10 }]\ntrue = [0.05, 0.3]\n\n"
)


def twinguard(*args):
    return subprocess.run(
        [sys.executable, "-m", "twinguard", *map(str, args)], capture_output=True, text=True, timeout=900
    )


@pytest.fixture(scope="module")
def banded(tmp_path_factory) -> Path:
    """A 4x4 mission whose gentle manoeuvre (the cheaper one) damages by band: 5 % below level 2, 30 % from it."""
    text = scenario_toml(
        name="banded",
        width=4,
        height=4,
        targets=((3, 3),),
        failure_level=4,
        gentle=5,
        aggressive=30,
        true_agg=0.15,
        failure_cost=200,
        threshold=0.5,
    )
    text = re.sub(r"\[parameters\.q_gen\]\n[^\[]*", BANDED, text, count=1)
    path = tmp_path_factory.mktemp("banded") / "banded.toml"
    path.write_text(text)
    assert [p for p in load_scenario(path).parameters] == ["q_gen_b0", "q_gen_b1", "q_agg"]
    return path


def test_a_sweep_of_a_banded_scenario_is_its_sequential_campaigns(banded, tmp_path):
    from twinguard.verifier.monitor import MissionModel, MonitorOptions
    from twinguard.verifier.monitor.series import fly_campaign as campaign

    out = tmp_path / "sweep"
    run = twinguard(
        "sweep", banded, "--set", "failure.cost=100,400", "--runs", RUNS, "--workers", 2, "--no-html", "--out", out
    )
    assert run.returncode in (0, 1, 5), run.stderr
    doc = json.loads((out / "sweep.json").read_text())
    assert [c["values"] for c in doc["configurations"]] == [{"failure.cost": 100}, {"failure.cost": 400}]
    for c in doc["configurations"]:
        s = load_scenario(out / c["scenario"])
        assert s.failure_cost == c["values"]["failure.cost"]
        mm = MissionModel(s, tmp_path / "ref" / c["folder"])
        reference = campaign(
            mm, MonitorOptions(seed=0).resolve(s, mm.parameters), RUNS, 0, tmp_path / "ref" / c["folder"]
        )
        got = json.loads((out / c["folder"] / "campaign.json").read_text())
        assert got == json.loads(json.dumps(json_safe(reference))), c["folder"]
        # one posterior per band: each band's error against its own true value
        assert set(got["posterior_error"]) == {"q_gen_b0", "q_gen_b1", "q_agg"}
        assert got["posterior_error"]["q_gen_b0"]["true"] == 0.05
        assert got["posterior_error"]["q_gen_b1"]["true"] == 0.3
    # the trials of every mission went to the band of the panel's level before the step
    for log in out.rglob("mission-seed*.jsonl"):
        for line in log.read_text().splitlines():
            r = json.loads(line)
            obs = r.get("observation") if r.get("kind") == "step" else None
            if obs and obs["parameter"] == "q_gen":
                levels = [obs["from"]["z1"], obs["from"]["z2"]]
                assert obs["trial_parameters"] == [f"q_gen_b{0 if z <= 1 else 1}" for z in levels], (log, obs)


def test_a_constrained_campaign_on_a_banded_scenario_flies_on_a_cluster_like_in_process(banded, tmp_path):
    args = ("campaign", banded, "--runs", RUNS, "--seed", 0, "--mode", "constrained", "--threshold", "0.5", "--no-html")
    here = twinguard(*args, "--workers", 0, "--out", tmp_path / "here")
    there = twinguard(*args, "--workers", 2, "--out", tmp_path / "there")
    assert here.returncode in (0, 1, 5, 6) and there.returncode == here.returncode, (here.stderr, there.stderr)
    doc = json.loads((tmp_path / "here" / "campaign.json").read_text())
    assert doc["settings"]["mode"] == "constrained"
    assert set(doc["posterior_error"]) == {"q_gen_b0", "q_gen_b1", "q_agg"}
    assert (tmp_path / "there" / "campaign.json").read_text() == (tmp_path / "here" / "campaign.json").read_text()
    # every planned step was planned in constrained mode: by the constrained solver where the
    # threshold binds (its optimum at least the minimum cost), else by the engine's min-cost policy
    # certified >= p, or the safest where no policy meets p
    planned = 0
    for seed in range(RUNS):
        for line in (tmp_path / "here" / f"mission-seed{seed}.jsonl").read_text().splitlines():
            r = json.loads(line)
            if r.get("kind") == "step" and isinstance(r.get("plan"), dict):
                planned += 1
                plan = r["plan"]
                assert plan["constrained"] in (
                    "min-cost policy meets p",
                    "infeasible",
                    "threshold binds: constrained solver",
                ), plan
                if plan["route"] == "storm":
                    assert (
                        plan["constrained_cost"] is None or plan["constrained_cost"] >= plan["min_cost"]["lower"] - 1e-9
                    ), plan
                elif plan["constrained"] == "min-cost policy meets p":
                    assert plan["policy"] == "min_cost" and plan["safety"]["lower"] >= 0.5, plan
    assert planned >= RUNS
