"""What runs on a Dask worker: one mission of a campaign (:func:`fly`), over a model the worker
builds once per configuration and keeps (:func:`model_for`).

A job is plain data (:class:`Job`): the scenario's text and the path it was loaded from, the
resolved settings, the seed, and the mission's unfinished log if the driver has one. The mission is
flown in a scratch folder of the worker; the finished log's bytes go back to the driver, which
alone writes the campaign folder. Missions in one worker process run one at a time (a lock), so a
worker started with several threads still flies each model from one thread at a time.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import shutil
import sys
import tempfile
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from twinguard.verifier.core.errors import UsageError

if TYPE_CHECKING:
    from twinguard.verifier.monitor import MissionSettings

STEPS_TOPIC = "twinguard-steps"  # the Dask event topic of the steps flown inside missions
KEEP_MODELS = 8  # configurations whose model a worker keeps (least recently used goes first)

_models: OrderedDict = OrderedDict()
_lock = threading.Lock()
_malloc_tuned = False

M_MMAP_THRESHOLD = -3  # glibc's mallopt parameter
MMAP_THRESHOLD = 32 << 20  # glibc's largest: 4 MiB x sizeof(long)


def _tune_malloc() -> None:
    """Serve allocations below 32 MiB from the heap again (glibc). Dask's nanny starts its workers
    with MALLOC_TRIM_THRESHOLD_ set, which switches off glibc's adaptive mmap threshold: every array
    above 128 KiB (a value vector at the paper's scale is 286 KB) was then mapped and unmapped afresh,
    zeroed page by page, and a monitor step took twice as long on a worker as in the driver's
    process (benchmarks/RESULTS.md). Process-wide, once; Dask's trim threshold is kept."""
    global _malloc_tuned
    if _malloc_tuned:
        return
    _malloc_tuned = True
    try:
        ctypes.CDLL("libc.so.6").mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)
    except (OSError, AttributeError):  # not glibc: nothing to tune
        pass


@dataclass(frozen=True)
class Job:
    """One mission: everything a worker needs, nothing it has to find on its own disk."""

    scenario_text: str  # the scenario file's text ...
    scenario_path: str  # ... and its path as the driver loaded it (logged in the header)
    cwd: str  # the driver's working folder (a relative scenario path is relative to it)
    precision: float
    max_states: int
    settings: MissionSettings  # resolved settings of the campaign, seed included
    log_name: str
    partial: bytes | None = None  # the mission's unfinished log, to continue
    kind: str = "scenario"  # scenario, or twin: the text is a twin file (its PRISM model beside it)
    model_sha256: str | None = None  # the model the driver built (a twin's PRISM file must be the same)

    @property
    def model_key(self) -> str:
        """The configuration a model is built for: the scenario's text, its path and the build options."""
        h = hashlib.sha256()
        for part in (self.kind, self.scenario_text, self.scenario_path, repr(self.precision), repr(self.max_states)):
            h.update(part.encode())
            h.update(b"\0")
        return h.hexdigest()

    @property
    def seed(self) -> int:
        return int(self.settings.seed or 0)


def _scenario(job: Job):
    """The scenario as the driver loaded it. The mission log's header carries the digest of the
    scenario *file* at its path, so the worker must see that file, with the same bytes (one machine,
    or a shared file system)."""
    from twinguard.generator import parse_scenario
    from twinguard.generator.twin import parse_twin

    path = Path(job.scenario_path)
    if not path.is_absolute() and Path.cwd() != Path(job.cwd):
        if not Path(job.cwd).is_dir():
            raise UsageError(
                f"the worker cannot see the driver's folder {job.cwd}",
                hint="run the Dask workers on a file system shared with the campaign's driver",
            )
        os.chdir(job.cwd)  # a worker process only: relative scenario paths resolve as the driver's do
    try:
        seen = path.read_bytes()
    except OSError as e:
        raise UsageError(
            f"the worker cannot read the scenario {job.scenario_path}: {e.strerror or e}",
            hint="run the Dask workers on a file system shared with the campaign's driver",
        ) from None
    if seen != job.scenario_text.encode("utf-8"):
        raise UsageError(
            f"the worker sees another version of {job.scenario_path} than the driver",
            hint="do not edit the scenario while a campaign runs; share one file system",
        )
    if job.kind == "twin":
        return parse_twin(job.scenario_text, job.scenario_path)
    return parse_scenario(job.scenario_text, job.scenario_path)


def model_for(job: Job):
    """The worker's MissionModel of the job's configuration, built on first use (call with the lock)."""
    from twinguard.verifier.monitor import MissionModel

    key = job.model_key
    if key in _models:
        _models.move_to_end(key)
        return _models[key][0]
    scenario = _scenario(job)
    work = Path(tempfile.mkdtemp(prefix="twinguard-model-"))
    mm = MissionModel(scenario, work, job.precision, job.max_states)
    if job.model_sha256 is not None and mm.model_sha256 != job.model_sha256:
        shutil.rmtree(work, ignore_errors=True)
        raise UsageError(
            f"the worker sees another version of the model {mm.prism} than the driver",
            hint="do not edit the model while a campaign runs; share one file system",
        )
    _models[key] = (mm, work)
    while len(_models) > KEEP_MODELS:
        _, (_, old) = _models.popitem(last=False)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    return mm


def adopt(job: Job, mm) -> None:
    """Use ``mm`` (built by the caller, who keeps its folder) for the job's configuration: flying
    in the driver's own process needs no second build."""
    with _lock:
        _models[job.model_key] = (mm, None)


STEPS_SECONDS = 0.25  # a worker reports a mission's steps at most this often (the first at once)


def _steps_reporter(job: Job, mm, tell: Callable[[int, int], None] | None):
    """The mission's progress callback: ``tell(steps flown, expected steps)`` after each step (the
    expected length as the monitor's bar has it). Without ``tell``, on a Dask worker, the same
    figures go to the driver as events of the topic ``STEPS_TOPIC`` keyed by the task, at most
    every STEPS_SECONDS; elsewhere nothing is told."""
    from twinguard.verifier.monitor.expected import expected_steps, spec_of

    if tell is None:
        dist = sys.modules.get("distributed")  # a Dask worker has imported it (see _worker_name)
        if dist is None:
            return None
        try:
            worker = dist.get_worker()
        except ValueError:  # not on a worker
            return None
        key, last = str(worker.get_current_task()), [-math.inf]

        def send(t: int, expected: int) -> None:
            now = time.monotonic()
            if now - last[0] >= STEPS_SECONDS:
                last[0] = now
                worker.log_event(STEPS_TOPIC, {"key": key, "t": t, "expected": expected})

        tell = send
    spec, cap = spec_of(mm.scenario), job.settings.steps

    def on_record(rec: dict) -> None:
        if rec.get("kind") == "step" and int(rec.get("t") or 0) > 0:
            tell(int(rec["t"]), expected_steps(spec, rec, cap))

    return on_record


def fly(job: Job, steps: Callable[[int, int], None] | None = None) -> dict:
    """Fly (or finish) one mission; its summary, the log's bytes and where and how long it ran.
    ``steps(flown, expected)`` is told after every step (on a Dask worker: events to the driver)."""
    from twinguard.verifier.monitor import Mission

    with _lock:
        _tune_malloc()
        built_before = job.model_key in _models
        mm = model_for(job)
        scratch = Path(tempfile.mkdtemp(prefix="twinguard-mission-"))
        try:
            log = scratch / job.log_name
            if job.partial:
                log.write_bytes(job.partial)
            t0 = time.perf_counter()
            # a scratch log: its bytes go to the driver, which writes the campaign's file; a worker
            # that dies loses the scratch folder anyway, so its records need no fsync
            mission = Mission(mm, job.settings, log, progress=_steps_reporter(job, mm, steps), durable=False)
            summary = mission.run(resume=True)
            seconds = time.perf_counter() - t0
            data = log.read_bytes()
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
    # notes name the scratch copy: say them of the campaign's own file, and only for a continued log
    notes = [n.replace(str(log), job.log_name) for n in mission.notes] if job.partial else []
    return {
        "seed": job.seed,
        "summary": summary,
        "log": data,
        "notes": notes,
        "seconds": seconds,
        "model_reused": built_before,
        "worker": _worker_name(),
        "pid": os.getpid(),
    }


def _worker_name() -> str:
    """The Dask worker's name, or the process id outside a worker. A Dask worker has imported
    ``distributed``; a process that has not is no worker, and importing it just to ask (seconds)
    was the largest cost of a small in-process campaign."""
    dist = sys.modules.get("distributed")
    if dist is not None:
        try:
            return str(dist.get_worker().name)
        except ValueError:
            pass
    return f"pid {os.getpid()}"
