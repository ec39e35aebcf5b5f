"""What a verify run stored, read back: scheduler files and the run folder around them.

The scheduler file (``scheduler*.json`` of verify, ``twinguard.scheduler/1``) names each state it
reaches by its variable values and gives an action, or a distribution {action: probability}
(:func:`read_scheduler`, :func:`scheduler_of`: errors name the file and the field). A run folder
says which of its schedulers the verdict is about (:func:`pick_scheduler`), which model it was
computed on (:func:`find_model`) and at which estimates (:func:`run_estimates`).
:mod:`.evaluate` evaluates such a scheduler under other parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from twinguard.verifier.core import schemas
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.jsonread import loads, not_json

SUM_TOLERANCE = 1e-6  # a randomised state's probabilities must sum to 1 within this
UNLABELLED = ""  # a file's null action: the state's one unlabelled command


@dataclass
class StoredScheduler:
    """A scheduler file read: its variables (without ``action``) and valuation -> {action: prob}."""

    path: str
    kind: str
    objective: str | None
    variables: list[str]
    table: dict  # tuple of ints -> {action: probability}
    initial: tuple | None

    @property
    def randomised(self) -> bool:
        return any(len(d) > 1 for d in self.table.values())


def field_error(path, field: str, message: str, hint: str | None = None) -> UsageError:
    return UsageError(f"{path}: {field}: {message}", hint=hint)


def read_scheduler(path: str | Path) -> StoredScheduler:
    """Read and check a scheduler file (errors name the file and the field)."""
    path = str(path)
    try:
        doc = loads(Path(path).read_text())
    except RecursionError:
        raise UsageError(f"{path}: the JSON is nested too deeply") from None
    except OSError as e:
        raise UsageError(f"{path}: cannot read the scheduler file ({e.strerror or e})") from None
    except ValueError as e:
        raise UsageError(f"{path}: line {getattr(e, 'lineno', '?')}: {not_json(e)}") from None
    return scheduler_of(doc, path)


def scheduler_of(doc: object, path: str) -> StoredScheduler:
    """Check a scheduler document (``twinguard.scheduler/1``); ``path``: the name its errors give."""
    if not isinstance(doc, dict) or doc.get("schema") != schemas.SCHEDULER:
        got = doc.get("schema") if isinstance(doc, dict) else type(doc).__name__
        raise field_error(
            path,
            "schema",
            f"expected {schemas.SCHEDULER!r}, got {got!r}",
            hint="give a scheduler*.json that twinguard verify wrote",
        )
    variables = doc.get("variables")
    if not (
        isinstance(variables, list)
        and variables
        and variables[-1] == "action"
        and all(isinstance(v, str) for v in variables)
    ):
        raise field_error(path, "variables", "must be a list of variable names ending in \"action\"")
    names = variables[:-1]
    states = doc.get("states")
    if not isinstance(states, list):
        raise field_error(path, "states", "must be a list of rows")
    table = {}
    for i, row in enumerate(states):
        where = f"states[{i}]"
        if not isinstance(row, list) or len(row) != len(variables):
            raise field_error(path, where, f"must be a row of {len(variables)} values ({', '.join(variables)})")
        key = []
        for v, x in zip(names, row[:-1]):
            if isinstance(x, bool):
                x = int(x)
            if not isinstance(x, int):
                raise field_error(path, f"{where}.{v}", f"{x!r} is not an integer or boolean")
            key.append(x)
        act = row[-1]
        if act is None:  # verify writes null for an unlabelled command: the state's one such choice
            dist = {UNLABELLED: 1.0}
        elif isinstance(act, str):
            dist = {act: 1.0}
        elif isinstance(act, dict) and act and all(isinstance(k, str) for k in act):
            dist = {}
            for k, p in act.items():
                if isinstance(p, bool) or not isinstance(p, (int, float)) or not math.isfinite(p) or not 0 <= p <= 1:
                    raise field_error(path, f"{where}.action.{k}", f"{p!r} is not a probability")
                if p > 0:
                    dist[k] = float(p)
            if abs(sum(dist.values()) - 1.0) > SUM_TOLERANCE:
                raise field_error(path, f"{where}.action", f"the probabilities sum to {sum(dist.values())!r}, not 1")
        else:
            raise field_error(path, f"{where}.action", f"{act!r} is neither an action name nor {{action: probability}}")
        if tuple(key) in table:
            raise field_error(path, where, "this state is listed twice")
        table[tuple(key)] = dist
    init = doc.get("initial_state")
    initial = None
    if isinstance(init, int) and not isinstance(init, bool) and 0 <= init < len(states):
        initial = tuple(int(x) for x in states[init][:-1])
    return StoredScheduler(
        path=path,
        kind=str(doc.get("kind", "")),
        objective=doc.get("objective"),
        variables=names,
        table=table,
        initial=initial,
    )


ROBUST_PLAN = "the robust plan of the run (report.json: robust)"  # why a scheduler was picked
VERDICT_SCHEDULER = "the scheduler the run's verdict is about (report.json: scheduler)"


def verdict_reason(report: dict) -> str:
    """Why :func:`verdict_scheduler` picks the scheduler it names."""
    return ROBUST_PLAN if isinstance(report.get("robust"), dict) else VERDICT_SCHEDULER


def verdict_scheduler(report: dict) -> str | None:
    """The file name of the scheduler a verify report's verdict is about: the robust plan's for a
    robust run, else the reported scheduler's (None: the report names none)."""
    if isinstance(report.get("robust"), dict):
        return "scheduler_robust.json"
    info = report.get("scheduler")
    return Path(info["path"]).name if isinstance(info, dict) and isinstance(info.get("path"), str) else None


def pick_scheduler(run_dir: Path) -> tuple[Path, str]:
    """The scheduler of a run folder the verdict is about, and why it was picked."""
    report = run_dir / "report.json"
    r = None
    if report.is_file():
        try:
            r = loads(report.read_text())
        except ValueError:
            r = None
    return verdict_scheduler_file(r if isinstance(r, dict) else None, run_dir)


def verdict_scheduler_file(report: dict | None, run_dir: Path) -> tuple[Path, str]:
    """The scheduler file of ``run_dir`` that the verify ``report`` (report.json's contents, or
    None) has its verdict about, and why it was picked."""
    found = sorted(run_dir.glob("scheduler*.json"))
    if not found:
        raise UsageError(
            f"{run_dir}: no scheduler*.json in this folder",
            hint="give a folder that twinguard verify wrote, or a scheduler file",
        )
    if report is not None:
        if isinstance(report.get("robust"), dict) and (run_dir / "scheduler_robust.json").is_file():
            return run_dir / "scheduler_robust.json", ROBUST_PLAN
        name = verdict_scheduler({k: v for k, v in report.items() if k != "robust"})
        if name and (run_dir / name).is_file():
            return run_dir / name, VERDICT_SCHEDULER
    if len(found) == 1:
        return found[0], "the only scheduler*.json of the folder"
    raise UsageError(
        f"{run_dir}: several schedulers ({', '.join(p.name for p in found)}) and no report.json naming one",
        hint="give the scheduler file itself",
    )


def find_model(folder: Path) -> Path:
    """The run folder's NAME.prism (report.json names it; else the only .prism file)."""
    report = folder / "report.json"
    if report.is_file():
        try:
            prism = loads(report.read_text()).get("model", {}).get("prism")
        except (ValueError, AttributeError):
            prism = None
        if isinstance(prism, str) and (folder / Path(prism).name).is_file():
            return folder / Path(prism).name
    found = sorted(folder.glob("*.prism"))
    if len(found) != 1:
        raise UsageError(
            f"{folder}: {'no' if not found else 'more than one'} .prism model next to the scheduler",
            hint="name the model with --model FILE.prism",
        )
    return found[0]


def run_estimates(folder: Path) -> dict[str, float] | None:
    """The parameter values the run was verified at (report.json: estimates), or None."""
    report = folder / "report.json"
    if not report.is_file():
        return None
    try:
        est = loads(report.read_text()).get("estimates")
        return {k: float(v["value"]) for k, v in est.items()}
    except (AttributeError, KeyError, TypeError, ValueError):
        return None
