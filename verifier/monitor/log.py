"""Writing the mission log (read with :mod:`verifier.core.missionlog`), and the checks a log must
pass before a mission resumes from it."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from generator import Scenario
from verifier.core.errors import LogError
from verifier.core.runs import json_safe


def scenario_digest(scenario: Scenario) -> str:
    try:
        return hashlib.sha256(Path(scenario.path).read_bytes()).hexdigest()
    except OSError:
        return hashlib.sha256(repr(scenario).encode()).hexdigest()


class MissionLog:
    """Append-only JSON lines; every record is flushed and fsynced before the loop goes on."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "a", encoding="utf-8")

    def write(self, record: dict) -> None:
        self._f.write(json.dumps(json_safe(record), separators=(",", ":")) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


def check_header(header: dict, scenario: Scenario, settings: dict, path: Path) -> None:
    """The log must come from the same scenario file and the same settings."""
    if header["scenario"]["sha256"] != scenario_digest(scenario):
        raise LogError(f"the log was written for another version of {header['scenario']['path']} "
                       f"(scenario file changed)", file=str(path), line=1,
                       hint="resume with the scenario the log was started with")
    logged = header["settings"]
    diff = [k for k in sorted(set(logged) | set(settings)) if logged.get(k) != settings.get(k)]
    if diff:
        shown = "; ".join(f"{k}: log {logged.get(k)!r} vs now {settings.get(k)!r}" for k in diff)
        raise LogError(f"the options differ from the log's: {shown}", file=str(path), line=1,
                       hint="resume with the same options, or leave them out to use the log's")


def check_chain(steps: list[dict], path: Path) -> None:
    """Each step must start where the previous one ended, and its cost add up."""
    try:
        for prev, r in zip(steps, steps[1:]):
            obs, where = r["observation"], f"line {r['_line']}"
            if obs is None:
                raise LogError(f"{where}: step t={r['t']} has no observation", file=str(path), line=r["_line"])
            if obs["from"] != prev["state"] or obs["to"] != r["state"]:
                raise LogError(f"{where}: the step does not continue from the previous state "
                               f"{short(prev['state'])}", file=str(path), line=r["_line"])
            if abs(prev["cumulative_cost"] + obs["cost"] - r["cumulative_cost"]) > 1e-9 * max(1.0, r["cumulative_cost"]):
                raise LogError(f"{where}: cumulative_cost does not add up", file=str(path), line=r["_line"])
    except (KeyError, TypeError) as e:
        raise LogError(f"a step record lacks or mistypes a field ({e})", file=str(path),
                       hint="the log is not a complete twinguard mission log") from None


def short(v: dict) -> str:
    """A state valuation as x=1,y=0,..."""
    return ",".join(f"{k}={x}" for k, x in v.items())
