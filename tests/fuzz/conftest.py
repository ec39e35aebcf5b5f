"""Shared inputs of the fuzz tests (a tiny scenario and missions flown on it); the table of
outcomes printed at the end of the session is tests/conftest.py's."""

from __future__ import annotations

import faulthandler
import json

import pytest

from tests.fuzz.harness import invoke
from tests.support import scenario_toml
from twinguard.verifier.core.missionlog import read_log

# a command that hangs in this process (CliRunner) would stop the session without a word
faulthandler.dump_traceback_later(3 * 3600, exit=True)

TINY = dict(width=3, height=3, failure_level=3, true_gen=0.1, true_agg=0.2)
BASE_SEEDS = range(6)


@pytest.fixture(scope="session")
def fuzz_root(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


@pytest.fixture(scope="session")
def tiny(fuzz_root):
    """The tiny scenario every mission of the fuzz tests flies (3 x 3 grid, failure level 3)."""
    path = fuzz_root / "tiny.toml"
    path.write_text(scenario_toml(**TINY))
    return path


class Flown:
    """A mission flown to its end: its folder, the log's bytes and records, the exit code."""

    def __init__(self, folder, code):
        self.folder = folder
        self.log = folder / "mission.jsonl"
        self.data = self.log.read_bytes()
        self.records = [json.loads(line) for line in self.data.decode().splitlines()]
        self.code = code
        header, self.steps, self.summary, _ = read_log(self.log, repair=False)

    def observations(self) -> list[dict]:
        """The mission as an observation stream: one {"action", "next"} line per step."""
        return [
            {"action": r["observation"]["action"], "next": r["observation"]["to"]}
            for r in self.steps
            if r["observation"] is not None
        ]


@pytest.fixture(scope="session")
def flown(fuzz_root, tiny) -> dict[int, Flown]:
    """Simulated missions of the tiny scenario, one per seed (their logs seed the log and stream fuzzing)."""
    out = {}
    for seed in BASE_SEEDS:
        folder = fuzz_root / f"flown-{seed}"
        run = invoke(["monitor", tiny, "--seed", seed, "--log", folder / "mission.jsonl", "--no-html"], how="fork")
        assert run.code in (0, 1, 5), run.describe()  # goal, crash, or an alert on the way
        out[seed] = Flown(folder, run.code)
    return out
