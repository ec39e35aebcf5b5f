"""Reading a mission log (``twinguard.mission-log/1``): the monitor resumes from it, the reports
draw it. Writing belongs to the monitor alone (verifier.monitor).

The log is append-only JSON lines: a header, one record per step (t = 0, 1, ...), and a summary.
Every record ends with a newline that is written and fsynced with it, so a last line without one
was cut short by a kill, whatever it holds.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from . import schemas
from .errors import LogError

VOLATILE = ("time", "timings", "created")      # wall-clock fields: differ between identical runs


def read_log(path: Path, *, repair: bool = True) -> tuple[dict, list[dict], dict | None, list[str]]:
    """(header, step records, summary or None, notes). A last line cut short by a kill was never a
    complete record: ``repair`` drops it from the file (before resuming), otherwise it is only
    skipped and noted (reading a stored run). Any other bad line is an error naming its line.
    Records carry their line number as ``_line`` (:func:`strip_internal` removes it)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise LogError(f"cannot read the mission log: {e.strerror or e}", file=str(path)) from None
    notes = []
    lines = raw.split(b"\n")
    tail = lines.pop()                    # after the last newline: b"" if the file ends cleanly
    if tail and not repair:
        notes.append(f"the last line of {path.name} is incomplete (a write cut short) and is not shown")
    elif tail:
        with open(path, "r+b") as f:
            f.truncate(len(raw) - len(tail))
            f.flush()
            os.fsync(f.fileno())
        notes.append(f"dropped an incomplete last line of {path} (a write cut short); the step is recomputed")
    records = []
    for n, line in enumerate(lines, start=1):
        try:
            rec = json.loads(line)
        except ValueError as e:
            raise LogError(f"line {n} is not JSON ({e.msg})", file=str(path), line=n,
                           hint="the log is append-only: restore it or start a new one") from None
        if not isinstance(rec, dict) or "kind" not in rec:
            raise LogError(f"line {n} is not a mission-log record", file=str(path), line=n)
        rec["_line"] = n
        records.append(rec)
    if not records or records[0]["kind"] != "header":
        raise LogError("the log has no header line", file=str(path), line=1,
                       hint="resume only logs written by `twinguard monitor`")
    header = records[0]
    if header.get("schema") != schemas.MISSION_LOG:
        raise LogError(f"unknown log schema {header.get('schema')!r}", file=str(path), line=1)
    steps = [r for r in records[1:] if r["kind"] == "step"]
    summaries = [r for r in records[1:] if r["kind"] == "summary"]
    for i, r in enumerate(steps):
        if r.get("t") != i:
            raise LogError(f"line {r['_line']}: step t={r.get('t')} where t={i} was expected", file=str(path),
                           line=r["_line"])
    return header, steps, (summaries[-1] if summaries else None), notes


def is_mission_log(path: Path) -> bool:
    """Does the file start with a mission-log header?"""
    try:
        with open(path, encoding="utf-8") as f:
            first = json.loads(f.readline() or "null")
    except (OSError, ValueError):
        return False
    return isinstance(first, dict) and first.get("schema") == schemas.MISSION_LOG


def strip_internal(rec: dict) -> dict:
    """A record without the reader's bookkeeping (``_line``)."""
    return {k: v for k, v in rec.items() if k != "_line"}


def strip_volatile(obj):
    """A record without its wall-clock fields (for comparing runs)."""
    if isinstance(obj, dict):
        return {k: strip_volatile(v) for k, v in obj.items() if k not in VOLATILE and k != "_line"}
    if isinstance(obj, list):
        return [strip_volatile(v) for v in obj]
    return obj
