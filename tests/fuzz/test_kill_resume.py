"""A fault test: `twinguard monitor` and `twinguard campaign` killed with SIGKILL at random moments
(seeded), resumed after every kill until they complete; the result must be what an uninterrupted
run gives -- the same log record by record (apart from wall-clock fields), a complete run folder,
the same campaign.json."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.fuzz.harness import ROOT, campaign_size
from tests.fuzz.outcomes import TALLY
from tests.support import DASK_CLUSTERS
from twinguard.verifier.core.missionlog import strip_volatile

pytestmark = DASK_CLUSTERS

SEED = 3  # the mission flown (tiny scenario)
MAX_ATTEMPTS = 400
RUN_FILES = ("policy_t0.json", "policy_final.json", "report.html", "report.md")


def start(args) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if k != "TWINGUARD_DEBUG"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    return subprocess.Popen(
        [sys.executable, "-m", "twinguard", *map(str, args)],
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )


def kill(proc: subprocess.Popen) -> None:
    """SIGKILL to the command and every child it started (one process group)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.communicate()


def lines_in(paths) -> int:
    n = 0
    for p in paths():
        try:
            n += p.read_bytes().count(b"\n")
        except OSError:
            pass
    return n


def run_to_completion(first_args, again_args, logs, rnd: random.Random, kills: int) -> tuple[int, int, str]:
    """Run, kill at a random moment (after the logs grew by a random number of lines, or after a
    random time), run ``again_args`` and so on; after ``kills`` kills let it finish. The final
    return code, the kills made and the final run's stderr."""
    made, args = 0, first_args
    for _ in range(MAX_ATTEMPTS):
        proc = start(args)
        try:
            if made < kills:
                if rnd.random() < 0.5:
                    target, deadline = lines_in(logs) + rnd.randint(1, 4), time.monotonic() + 60
                    while proc.poll() is None and lines_in(logs) < target and time.monotonic() < deadline:
                        time.sleep(0.001)
                else:
                    try:
                        proc.wait(timeout=rnd.uniform(0.0, 4.0))
                    except subprocess.TimeoutExpired:
                        pass
                if proc.poll() is None:
                    kill(proc)
                    made += 1
                    args = again_args
                    continue
            _, err = proc.communicate(timeout=300)
            assert proc.returncode >= 0, f"died by signal {-proc.returncode}:\n{err.decode()}"
            return proc.returncode, made, err.decode()
        finally:
            if proc.poll() is None:
                kill(proc)
    raise AssertionError(f"no complete run after {MAX_ATTEMPTS} attempts")


def records(log: Path) -> list[dict]:
    return [strip_volatile(json.loads(line)) for line in log.read_text().splitlines()]


@pytest.fixture(scope="module")
def uninterrupted(tiny, tmp_path_factory):
    """The mission and the campaign, each run once without a kill (the campaign in one process,
    --workers 0: its result is the same on any cluster, and the killed ones run on a local cluster)."""
    root = tmp_path_factory.mktemp("uninterrupted")
    mission = start(["monitor", tiny, "--seed", SEED, "--log", root / "mission" / "mission.jsonl"])
    mission_err = mission.communicate(timeout=300)[1].decode()
    campaign = start(["campaign", tiny, "--runs", 3, "--seed", 0, "--workers", 0, "--out", root / "campaign"])
    campaign_err = campaign.communicate(timeout=300)[1].decode()
    assert mission.returncode in (0, 1, 5), mission_err
    assert campaign.returncode in (0, 1, 5), campaign_err
    return {
        "log": records(root / "mission" / "mission.jsonl"),
        "code": mission.returncode,
        "campaign_code": campaign.returncode,
        "campaign": json.loads((root / "campaign" / "campaign.json").read_text()),
        "campaign_logs": {p.name: records(p) for p in (root / "campaign").glob("mission-seed*.jsonl")},
    }


def kill_and_resume_monitor(tiny, folder: Path, uninterrupted, kills: int, rnd: random.Random) -> int:
    log = folder / "mission.jsonl"
    args = ["monitor", tiny, "--seed", SEED, "--log", log]
    code, made, err = run_to_completion(args, [*args, "--resume"], lambda: [log], rnd, kills)
    assert "Traceback" not in err and "internal error" not in err, err
    assert code == uninterrupted["code"], err
    got = records(log)
    assert len(got) == len(uninterrupted["log"]), f"{len(got)} records after {made} kills"
    for n, (a, b) in enumerate(zip(got, uninterrupted["log"]), 1):
        assert a == b, f"line {n} differs after {made} kills"
    for name in RUN_FILES:
        assert (folder / name).is_file(), f"{name} missing after {made} kills"
    assert any((folder / "figures").glob("*.svg")), f"no figures after {made} kills"
    return made


def kill_and_rerun_campaign(tiny, folder: Path, uninterrupted, kills: int, rnd: random.Random) -> int:
    args = ["campaign", tiny, "--runs", 3, "--seed", 0, "--out", folder]
    code, made, err = run_to_completion(args, args, lambda: sorted(folder.glob("mission-seed*.jsonl")), rnd, kills)
    assert code == uninterrupted["campaign_code"], err
    assert json.loads((folder / "campaign.json").read_text()) == uninterrupted["campaign"], f"after {made} kills"
    assert {p.name: records(p) for p in folder.glob("mission-seed*.jsonl")} == uninterrupted["campaign_logs"]
    return made


def kill_many(check, tiny, root: Path, uninterrupted, total: int) -> tuple[int, int]:
    """Runs of ``check`` in fresh folders, each killed 1-6 times (or fewer: it may finish first),
    until ``total`` kills are made; (kills, runs)."""
    rnd = random.Random(0)
    made = runs = 0
    surface = "kill -9 and resume: " + check.__name__.split("_")[-1]
    while made < total:
        t0 = time.monotonic()
        kills = check(tiny, root / f"run{runs}", uninterrupted, kills=rnd.randint(1, 6), rnd=rnd)
        TALLY.count(surface, 0, f"the same result after {kills} kills", time.monotonic() - t0)
        made += kills
        runs += 1
    return made, runs


def test_monitor_killed_and_resumed_gives_the_same_log(tiny, tmp_path, uninterrupted):
    kill_many(kill_and_resume_monitor, tiny, tmp_path, uninterrupted, total=4)


def test_campaign_killed_and_rerun_gives_the_same_campaign(tiny, tmp_path, uninterrupted):
    kill_many(kill_and_rerun_campaign, tiny, tmp_path, uninterrupted, total=3)


@pytest.mark.fuzz
def test_many_kills_of_monitor(tiny, tmp_path, uninterrupted, capsys):
    made, runs = kill_many(kill_and_resume_monitor, tiny, tmp_path, uninterrupted, campaign_size(50))
    with capsys.disabled():
        print(
            f"\nkill/resume: {made} kills over {runs} missions, each resumed to the uninterrupted log "
            f"and a complete run folder"
        )


@pytest.mark.fuzz
def test_many_kills_of_campaign(tiny, tmp_path, uninterrupted, capsys):
    made, runs = kill_many(kill_and_rerun_campaign, tiny, tmp_path, uninterrupted, campaign_size(50))
    with capsys.disabled():
        print(f"\nkill/resume: {made} kills over {runs} campaigns, each re-run to the same campaign.json")
