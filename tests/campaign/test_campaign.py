"""Campaigns on real Dask clusters give what a sequential run gives: the same mission logs (apart
from wall-clock fields), the same campaign.json, the same exit code -- with a worker killed
mid-campaign, and when a folder is resumed."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.support import DASK_CLUSTERS, valid
from twinguard.generator import load_scenario
from twinguard.verifier.core.missionlog import strip_volatile
from twinguard.verifier.core.outcomes import campaign_exit_code, mission_exit_code
from twinguard.verifier.core.runs import json_safe

pytestmark = DASK_CLUSTERS

RUNS = 8
TIMEOUT = 600


def twinguard(*args, cwd=None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "twinguard", *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=cwd
    )


def records(log: Path) -> list[dict]:
    return [strip_volatile(json.loads(line)) for line in log.read_text().splitlines()]


@pytest.fixture(scope="module")
def reference(small, tmp_path_factory):
    """The campaign flown one mission after another by twinguard.verifier.monitor.series, in this process."""
    from twinguard.verifier.monitor import MissionModel, MonitorOptions
    from twinguard.verifier.monitor.series import fly_campaign as campaign

    out = tmp_path_factory.mktemp("sequential")
    s = load_scenario(small)
    mm = MissionModel(s, out)
    settings = MonitorOptions(seed=0).resolve(s, mm.parameters)
    doc = campaign(mm, settings, RUNS, 0, out)
    text = json.dumps(json_safe(doc), indent=2) + "\n"
    code = campaign_exit_code(mission_exit_code(m["outcome"], m["alerts"]) for m in doc["missions"])
    return {"dir": out, "json": text, "doc": doc, "code": code}


def assert_same_as(reference, out: Path) -> None:
    valid(out / "campaign.json")
    assert (out / "campaign.json").read_text() == reference["json"]
    for seed in range(RUNS):
        name = f"mission-seed{seed}.jsonl"
        assert records(out / name) == records(reference["dir"] / name), name


def test_reference_is_a_real_campaign(reference):
    """The comparison means something: the missions differ from seed to seed."""
    doc = reference["doc"]
    assert doc["schema"] == "twinguard.campaign/1"
    assert len({m["actual_cost"] for m in doc["missions"]}) > 1
    assert all(set(m["switches"]) == {"manoeuvre", "policy"} for m in doc["missions"])


def test_a_worker_killed_mid_campaign_loses_nothing(local_dask, small, reference, tmp_path):
    from distributed import Client

    out = tmp_path / "campaign"
    proc = twinguard(
        "campaign", small, "--runs", RUNS, "--seed", 0, "--scheduler", local_dask.address, "--out", out, "--no-html"
    )
    killed = None
    try:
        with Client(local_dask.address, timeout=60) as client:
            deadline = time.monotonic() + TIMEOUT
            while killed is None:
                assert proc.poll() is None, proc.communicate()[1].decode()
                assert time.monotonic() < deadline, "no mission finished in time"
                if any(out.glob("mission-seed*.jsonl")):  # the workers have built their models
                    names = {a: w["name"] for a, w in client.scheduler_info(n_workers=-1)["workers"].items()}
                    busy = [names[a] for a, tasks in client.processing().items() if tasks and a in names]
                    if busy:
                        killed = busy[0]
                        local_dask.kill(killed)  # with a mission in flight
                time.sleep(0.05)
        _, err = proc.communicate(timeout=TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
    err = err.decode()
    assert "Traceback" not in err, err
    assert proc.returncode == reference["code"], err
    assert_same_as(reference, out)
    timings = json.loads((out / "timings.json").read_text())
    assert len(timings["missions"]) == RUNS
    survivors = {name for name in local_dask.workers if name != killed}
    assert {m["worker"] for m in timings["missions"].values()} & survivors, timings


def _seed_folder(reference, out: Path, finished: int, partial_seed: int) -> dict[str, bytes]:
    """A campaign folder left by a killed run: ``finished`` logs and one log cut after 4 lines."""
    out.mkdir()
    kept = {}
    for seed in range(finished):
        name = f"mission-seed{seed}.jsonl"
        shutil.copy(reference["dir"] / name, out / name)
        kept[name] = (out / name).read_bytes()
    lines = (reference["dir"] / f"mission-seed{partial_seed}.jsonl").read_bytes().splitlines(keepends=True)
    (out / f"mission-seed{partial_seed}.jsonl").write_bytes(b"".join(lines[:4]))
    (out / ".twinguard").write_text('{"kind": "campaign", "version": "test"}\n')
    return kept


def check_resumed(reference, out: Path, kept: dict[str, bytes], err: str, code: int) -> None:
    assert "Traceback" not in err, err
    assert code == reference["code"], err
    for name, data in kept.items():
        assert (out / name).read_bytes() == data, f"{name} was flown again"
    assert_same_as(reference, out)
    assert json.loads((out / "timings.json").read_text())["last_run"]["missions_flown"] == RUNS - len(kept)


def test_resume_flies_only_what_is_missing(small, reference, tmp_path):
    out = tmp_path / "campaign"
    kept = _seed_folder(reference, out, finished=3, partial_seed=3)
    proc = twinguard("campaign", small, "--runs", RUNS, "--seed", 0, "--workers", 0, "--out", out, "--no-html")
    _, err = proc.communicate(timeout=TIMEOUT)
    check_resumed(reference, out, kept, err.decode(), proc.returncode)


def test_resume_on_the_ci_cluster(ci_scheduler, small, reference, tmp_path):
    """The same on the cluster .ci/run started: the cut log is continued by a remote worker."""
    out = tmp_path / "campaign"
    kept = _seed_folder(reference, out, finished=2, partial_seed=5)
    proc = twinguard(
        "campaign", small, "--runs", RUNS, "--seed", 0, "--scheduler", ci_scheduler, "--out", out, "--no-html"
    )
    _, err = proc.communicate(timeout=TIMEOUT)
    check_resumed(reference, out, kept, err.decode(), proc.returncode)


def test_workers_and_scheduler_exclude_each_other(small, tmp_path):
    proc = twinguard(
        "campaign", small, "--runs", 2, "--workers", 2, "--scheduler", "tcp://127.0.0.1:1", "--out", tmp_path / "c"
    )
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 2
    assert "--workers and --scheduler exclude each other" in err.decode()


def test_a_constrained_campaign_flies_on_a_local_cluster_like_in_process(small, tmp_path):
    """Constrained planning forks (Storm's multi() under its time limit): the cluster's workers are
    not daemons, so the missions fly there as they do in this process. (One worker flies both: that
    missions spread over several workers alike is test_a_worker_killed_mid_campaign_loses_nothing's.)"""
    args = ("campaign", small, "--runs", 2, "--seed", 0, "--mode", "constrained", "--threshold", "0.8", "--no-html")
    here, there = tmp_path / "here", tmp_path / "there"
    p0 = twinguard(*args, "--workers", 0, "--out", here)
    _, err0 = p0.communicate(timeout=TIMEOUT)
    p2 = twinguard(*args, "--workers", 1, "--out", there)
    _, err2 = p2.communicate(timeout=TIMEOUT)
    assert "daemon" not in err2.decode() and "internal error" not in err2.decode(), err2.decode()
    assert p2.returncode == p0.returncode and p0.returncode in (0, 1, 5, 6), err0.decode()
    assert (there / "campaign.json").read_text() == (here / "campaign.json").read_text()
    for seed in range(2):
        name = f"mission-seed{seed}.jsonl"
        assert records(there / name) == records(here / name), name


def test_a_cluster_without_workers_gives_up_and_a_rerun_with_workers_completes(small, tmp_path):
    """No worker alive (none started, or all died e.g. failing to import twinguard): the campaign
    does not wait for ever; the missions still waiting are reported to re-run (exit 6), and a re-run
    once workers are there flies them to the campaign a sequential run gives."""
    import os

    from tests.campaign.conftest import start_local_dask

    cluster = start_local_dask(tmp_path, workers=0)
    out = tmp_path / "campaign"
    args = ("campaign", small, "--runs", 2, "--seed", 0, "--scheduler", cluster.address, "--out", out, "--no-html")
    try:
        env = {**os.environ, "TWINGUARD_NO_WORKER_SECONDS": "3"}
        proc = subprocess.run(
            [sys.executable, "-m", "twinguard", *map(str, args)],
            capture_output=True,
            text=True,
            timeout=TIMEOUT,
            env=env,
        )
        assert proc.returncode == 6, proc.stderr
        assert "had no worker for 3 s" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
        assert not list(out.glob("mission-seed*.jsonl"))
        cluster.start_worker("late")
        cluster.wait_for_workers(1)
        again = twinguard(*args)
        _, err = again.communicate(timeout=TIMEOUT)
        assert again.returncode in (0, 1, 5), err.decode()
    finally:
        cluster.stop()
    here = tmp_path / "here"
    seq = twinguard("campaign", small, "--runs", 2, "--seed", 0, "--workers", 0, "--out", here, "--no-html")
    seq.communicate(timeout=TIMEOUT)
    assert (out / "campaign.json").read_text() == (here / "campaign.json").read_text()
