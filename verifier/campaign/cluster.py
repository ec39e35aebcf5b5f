"""The Dask side: a client on a local or remote cluster, and missions run as its tasks with their
progress (done / running / failed) reported as they go."""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

from twinguard.verifier.core.errors import TwinguardError, UsageError

from .worker import STEPS_TOPIC, Job, fly

if TYPE_CHECKING:
    from distributed import Client, LocalCluster

POLL_SECONDS = 0.5
CONNECT_SECONDS = 20
NO_WORKER_ENV = "TWINGUARD_NO_WORKER_SECONDS"
NO_WORKER_SECONDS = 120.0  # missions left waiting this long with no worker alive are given up


def no_worker_seconds() -> float:
    """How long a campaign waits while its cluster has no worker at all (none started, or every one
    died, e.g. failing to import twinguard) before it gives up on the missions still waiting:
    $TWINGUARD_NO_WORKER_SECONDS, default 120 s."""
    raw = os.environ.get(NO_WORKER_ENV)
    if raw is None:
        return NO_WORKER_SECONDS
    try:
        value = float(raw)
    except ValueError:
        value = -1.0
    if not value > 0:
        raise UsageError(f"${NO_WORKER_ENV} must be a positive number of seconds, got {raw!r}")
    return value


@dataclass
class Progress:
    """Where the missions stand; handed to the progress callback after every change. Inside the
    missions: ``steps`` flown over all missions and the ``expected`` steps of all of them (a
    finished mission counts what it flew; the others are sized as the monitor's bar is,
    :func:`twinguard.verifier.monitor.expected.expected_steps`)."""

    total: int
    done: int = 0  # finished, this run or an earlier one (resumed)
    running: int = 0  # on a worker right now
    failed: int = 0
    last: str = ""  # what just happened ("seed 7: goal", "seed 3 failed: ...")
    workers: int = 0
    steps: int = 0
    expected: int = 0
    _missions: dict[str, tuple[int, int]] = field(default_factory=dict, repr=False)

    def mission(self, key: str, flown: int, expected: int, *, over: bool = False) -> None:
        """Mission ``key`` has flown ``flown`` steps of ``expected``; ``over``: it flew its last one.
        The steps flown never go back (a mission run again after its worker died counts once)."""
        old_flown, old_expected = self._missions.get(key, (0, 0))
        flown = flown if over else max(old_flown, flown)
        expected = flown if over else max(flown, expected)
        self._missions[key] = (flown, expected)
        self.steps += flown - old_flown
        self.expected += expected - old_expected

    def flown(self, key: str) -> int:
        return self._missions.get(key, (0, 0))[0]


@dataclass
class Failure:
    seed: int
    key: str
    error: str
    exit_code: int


class Cluster:
    """``with Cluster(workers=N) as c`` (a LocalCluster of N worker processes, one thread each;
    default: the machine's cores) or ``Cluster(scheduler="tcp://HOST:PORT")`` (an existing
    cluster; its workers must see the campaign's scenario files, as on one machine)."""

    def __init__(self, workers: int | None = None, scheduler: str | None = None) -> None:
        if workers is not None and scheduler is not None:
            raise UsageError(
                "--workers and --scheduler exclude each other",
                hint="--workers N starts a local cluster; --scheduler uses an existing one",
            )
        if workers is not None and workers < 1:
            raise UsageError(f"--workers must be at least 1, got {workers}")
        self.workers = None if scheduler is not None else (workers or os.cpu_count() or 1)
        self.scheduler = scheduler
        self.client: Client | None = None  # connected in __enter__
        self._cluster: LocalCluster | None = None

    def __enter__(self) -> Cluster:
        try:
            from distributed import Client, LocalCluster
        except ImportError:  # pragma: no cover - a dependency of twinguard
            raise UsageError(
                "campaigns on a cluster need Dask's distributed package", hint="pip install 'distributed'"
            ) from None
        if self.scheduler is not None:
            try:
                self.client = Client(self.scheduler, timeout=CONNECT_SECONDS)
            except (OSError, TimeoutError, ValueError) as e:
                raise UsageError(
                    f"cannot reach the Dask scheduler at {self.scheduler}: {e}",
                    hint="start one with `dask scheduler` and workers with "
                    "`DASK_DISTRIBUTED__WORKER__DAEMON=False dask worker ADDRESS`",
                ) from None
        else:
            import dask

            # not daemons: a mission may fork (Storm's multi() under its time limit, isolated checks)
            with dask.config.set({"distributed.worker.daemon": False}):
                self._cluster = LocalCluster(
                    n_workers=self.workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    # the scheduler's HTTP server (health, metrics) still starts without the
                    # dashboard, on 8787 unless told: a free port, so no "8787 in use" warning
                    scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                    silence_logs=logging.CRITICAL,
                    host="127.0.0.1",
                )
            self.client = Client(self._cluster)
        return self

    def __exit__(self, *exc: object) -> Literal[False]:
        if self.client is not None:
            self.client.close()
        if self._cluster is not None:
            self._cluster.close()
        return False

    def _connected(self) -> Client:
        if self.client is None:
            raise UsageError("the cluster is not started", hint="use it as `with Cluster(...) as cluster: ...`")
        return self.client

    def worker_count(self) -> int:
        return len(self._connected().scheduler_info(n_workers=-1).get("workers", {}))

    def run(
        self,
        jobs: Iterable[tuple[str, Job]],
        on_result: Callable[[str, Job, dict], None],
        progress: Progress,
        tell: Callable[[Progress], None] | None = None,
    ) -> list[Failure]:
        """Submit every (key, job); ``on_result(key, job, result)`` for each finished mission, in the
        order they finish. A mission whose worker dies is run again by Dask on another worker (up to
        the scheduler's ``allowed-failures``); a mission that raises is a :class:`Failure` (it would
        fail again: the same inputs give the same mission). The workers report the steps flown
        inside their missions as Dask events (:data:`STEPS_TOPIC`, :func:`.worker.fly`)."""
        jobs = list(jobs)
        futures: dict = {}
        latest: dict[str, tuple[int, int]] = {}  # key -> (steps flown, expected), from the workers' events

        def on_steps(event) -> None:  # on the client's event loop: only store
            _, msg = event
            latest[str(msg["key"])] = (int(msg["t"]), int(msg["expected"]))

        self._connected().subscribe_topic(STEPS_TOPIC, on_steps)
        try:
            return self._run(jobs, futures, latest, on_result, progress, tell)
        finally:
            try:
                self._connected().unsubscribe_topic(STEPS_TOPIC)
            except (ValueError, OSError):  # the connection is gone: nothing to unsubscribe
                pass

    def _run(self, jobs, futures, latest, on_result, progress: Progress, tell) -> list[Failure]:
        from distributed import wait

        for i, (key, job) in enumerate(jobs):
            # in the order given (earlier first)
            futures[self._connected().submit(fly, job, key=key, pure=False, retries=0, priority=-i)] = (key, job)
        pending, failures = set(futures), []
        tell = tell or (lambda p: None)
        patience, alone_since = no_worker_seconds(), None
        while pending:
            try:
                finished, pending = wait(pending, timeout=POLL_SECONDS, return_when="FIRST_COMPLETED")
            except TimeoutError:  # nothing finished within the poll: report the running count
                finished = set()
            running = {futures[f][0] for f in pending} | {futures[f][0] for f in finished}
            for key, (flown, expected) in list(latest.items()):
                if key in running:  # a late event of a finished mission changes nothing
                    progress.mission(key, flown, expected)
            for fut in finished:
                key, job = futures[fut]
                if fut.status == "finished":
                    result = fut.result()
                    on_result(key, job, result)
                    progress.mission(key, int(result["summary"].get("steps") or 0), 0, over=True)
                    progress.done += 1
                    progress.last = f"seed {job.seed}: {result['summary'].get('outcome')}"
                else:
                    failures.append(_failure(fut, key, job))
                    progress.mission(key, progress.flown(key), 0, over=True)  # it flies no further
                    progress.failed += 1
                    progress.last = f"seed {job.seed} failed: {failures[-1].error}"
                fut.release()
            progress.running = self._running(pending)
            progress.workers = self.worker_count()
            tell(progress)
            if progress.workers:
                alone_since = None
            elif pending:
                alone_since = alone_since or time.monotonic()
                if time.monotonic() - alone_since > patience:
                    failures += self._give_up(pending, futures, patience, progress)
                    tell(progress)
                    break
        return failures

    def _give_up(self, pending, futures, patience: float, progress: Progress) -> list[Failure]:
        """The missions still waiting when no worker was alive for ``patience`` seconds: each a
        failure to re-run (exit 6), nothing flown is lost."""
        where = f"the Dask cluster at {self.scheduler}" if self.scheduler else "the local Dask cluster"
        out = []
        for fut in sorted(pending, key=lambda f: futures[f][1].seed):
            key, job = futures[fut]
            out.append(
                Failure(
                    job.seed,
                    key,
                    f"{where} had no worker for {patience:g} s (none started, or every "
                    f"one died); start workers and re-run to fly it",
                    6,
                )
            )
            fut.cancel()
        progress.failed += len(out)
        progress.last = f"no worker for {patience:g} s: {len(out)} missions left to re-run"
        return out

    def _running(self, pending) -> int:
        keys = {f.key for f in pending}
        try:
            processing = self._connected().processing()
        except (OSError, TimeoutError):
            return 0
        # a worker holds more tasks than it runs (its queue): count at most one per thread
        threads = {
            a: w.get("nthreads", 1) for a, w in self._connected().scheduler_info(n_workers=-1)["workers"].items()
        }
        return sum(min(threads.get(a, 1), sum(1 for k in tasks if k in keys)) for a, tasks in processing.items())


def _failure(fut, key: str, job: Job) -> Failure:
    try:
        exc = fut.exception()
    except Exception as e:  # the future itself was lost (cancelled, scheduler gone)
        exc = e
    if isinstance(exc, TwinguardError):
        return Failure(job.seed, key, exc.format(), exc.exit_code)
    name = type(exc).__name__
    if name == "KilledWorker":
        return Failure(job.seed, key, "its workers died too often (Dask's allowed-failures); re-run to fly it", 6)
    return Failure(job.seed, key, f"{name}: {exc}", 4)
