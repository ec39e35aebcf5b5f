"""Writing the mission log (read with :mod:`twinguard.verifier.core.missionlog`), and the checks a log must
pass before a mission resumes from it."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from twinguard.generator import MissionSource
from twinguard.generator.twin import Twin
from twinguard.verifier.core import schemas
from twinguard.verifier.core.errors import LogError
from twinguard.verifier.core.files import open_append
from twinguard.verifier.core.missionlog import GENESIS, chained, strip_volatile
from twinguard.verifier.core.runs import json_safe
from twinguard.verifier.core.tolerances import RECORDED

from .settings import MissionSettings


def scenario_digest(scenario: MissionSource) -> str:
    """SHA-256 of the scenario file (of a twin: of its settings, :meth:`Twin.digest`)."""
    if isinstance(scenario, Twin):
        return scenario.digest()
    try:
        return hashlib.sha256(Path(scenario.path).read_bytes()).hexdigest()
    except OSError:
        return hashlib.sha256(repr(scenario).encode()).hexdigest()


class MissionLog:
    """Append-only JSON lines, hash-chained (twinguard.verifier.core.missionlog); every record is flushed and
    fsynced before the loop goes on. ``last_hash``: the hash of the log's last record (on resume).
    ``durable=False``: flushed only, not fsynced -- for a scratch log whose bytes are handed on and
    which nothing resumes from after a crash (a campaign worker's)."""

    def __init__(self, path: Path, last_hash: str = GENESIS, *, durable: bool = True) -> None:
        self.path = Path(path)
        self.last_hash = last_hash
        self.durable = durable
        self._f = open_append(self.path)  # O_APPEND | O_NOFOLLOW: a symbolic link is refused

    def write(self, record: dict) -> dict:
        """Append ``record`` with its place in the chain; returns what was written."""
        rec = chained(json_safe(record), self.last_hash)
        self._f.write(json.dumps(rec, separators=(",", ":")) + "\n")
        self._f.flush()
        if self.durable:
            os.fsync(self._f.fileno())
        self.last_hash = rec["hash"]
        return rec

    def close(self) -> None:
        self._f.close()


def check_header(
    header: dict,
    scenario: MissionSource,
    settings: MissionSettings,
    priors: dict,
    path: Path,
    model_sha256: str | None = None,
) -> None:
    """The log must come from the same scenario file, the same settings (valid ones: a bad value
    is refused naming its field) and the scenario's priors."""
    if header.get("schema") != schemas.MISSION_LOG:
        raise LogError(
            f"the log has schema {header.get('schema')!r}, without the hash chain {schemas.MISSION_LOG} resumes from",
            file=str(path),
            line=1,
            hint="it was written by an older twinguard: start a new mission (twinguard report still shows it)",
        )
    if header["scenario"]["sha256"] != scenario_digest(scenario):
        what = "twin (its file or options changed)" if isinstance(scenario, Twin) else "scenario file changed"
        raise LogError(
            f"the log was written for another version of {header['scenario']['path'] or header['scenario']['name']} "
            f"({what})",
            file=str(path),
            line=1,
            hint="resume with the scenario the log was started with",
        )
    if model_sha256 is not None and header.get("model_sha256") not in (None, model_sha256):
        raise LogError(
            "the log was written for another version of the model (its PRISM file changed)",
            file=str(path),
            line=1,
            hint="resume with the model the log was started with",
        )
    logged = header.get("settings")
    MissionSettings.from_dict(logged, file=str(path), line=1)
    diff = settings.differences(logged if isinstance(logged, dict) else {})
    if diff:
        shown = "; ".join(diff)
        raise LogError(
            f"the options differ from the log's: {shown}",
            file=str(path),
            line=1,
            hint="resume with the same options, or leave them out to use the log's",
        )
    if header.get("priors") != priors:
        raise LogError(
            "the log's priors are not the scenario's",
            file=str(path),
            line=1,
            hint="resume with the scenario the log was started with",
        )


def check_same(logged: dict, recomputed: dict, path: Path, what: str) -> None:
    """A logged record must be what the monitor computes again from the log's own inputs (apart
    from wall-clock fields and the chain)."""
    a, b = strip_volatile(logged), strip_volatile(recomputed)
    if a != b:
        keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        raise LogError(
            f"line {logged['_line']}: {what} is not what the log's own inputs give again "
            f"(differs in {', '.join(keys)})",
            file=str(path),
            line=logged["_line"],
            hint="the log is evidence: restore the original, or start a new mission",
        )


def check_continuity(steps: list[dict], path: Path) -> None:
    """Each step must start where the previous one ended, and its cost add up."""
    try:
        for prev, r in zip(steps, steps[1:]):
            obs, where = r["observation"], f"line {r['_line']}"
            if obs is None:
                raise LogError(f"{where}: step t={r['t']} has no observation", file=str(path), line=r["_line"])
            if obs["from"] != prev["state"] or obs["to"] != r["state"]:
                raise LogError(
                    f"{where}: the step does not continue from the previous state {short(prev['state'])}",
                    file=str(path),
                    line=r["_line"],
                )
            if abs(prev["cumulative_cost"] + obs["cost"] - r["cumulative_cost"]) > RECORDED * max(
                1.0, r["cumulative_cost"]
            ):
                raise LogError(f"{where}: cumulative_cost does not add up", file=str(path), line=r["_line"])
    except (KeyError, TypeError) as e:
        raise LogError(
            f"a step record lacks or mistypes a field ({e})",
            file=str(path),
            hint="the log is not a complete twinguard mission log",
        ) from None


def short(v: dict) -> str:
    """A state valuation as x=1,y=0,..."""
    return ",".join(f"{k}={x}" for k, x in v.items())
