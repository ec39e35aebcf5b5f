"""Real Dask clusters for the campaign tests: a scheduler and two workers started as subprocesses
(`dask scheduler`, `dask worker`) on 127.0.0.1, and the CI's own cluster when .ci/run started one
(its address in $TWINGUARD_DASK_SCHEDULER)."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from tests.support import write_scenario

SCHEDULER_ENV = "TWINGUARD_DASK_SCHEDULER"
START_SECONDS = 90
ROOT = Path(__file__).resolve().parents[2]


def dask_command() -> list[str]:
    exe = Path(sys.executable).with_name("dask")
    return [str(exe)] if exe.exists() else [shutil.which("dask") or "dask"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class LocalDask:
    """A scheduler and its workers, each a process group of its own (a worker is a nanny and its
    worker process: killing the group kills both)."""

    address: str
    scheduler: subprocess.Popen
    workers: dict[str, subprocess.Popen] = field(default_factory=dict)
    log_dir: Path | None = None

    def start_worker(self, name: str) -> None:
        log = open(self.log_dir / f"{name}.log", "wb")
        self.workers[name] = subprocess.Popen(
            [
                *dask_command(),
                "worker",
                self.address,
                "--name",
                name,
                "--nthreads",
                "1",
                "--no-dashboard",
                "--host",
                "127.0.0.1",
                "--death-timeout",
                "60",
            ],
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            cwd=ROOT,
            env={**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"},
        )  # missions may fork

    def wait_for_workers(self, n: int) -> None:
        from distributed import Client

        deadline = time.monotonic() + START_SECONDS
        with Client(self.address, timeout=START_SECONDS) as c:
            while len(c.scheduler_info(n_workers=-1)["workers"]) < n:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"fewer than {n} Dask workers after {START_SECONDS} s; see {self.log_dir}")
                time.sleep(0.2)

    def kill(self, name: str) -> None:
        proc = self.workers[name]
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)

    def stop(self) -> None:
        for proc in [*self.workers.values(), self.scheduler]:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
                try:
                    proc.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()


def start_local_dask(log_dir: Path, workers: int = 2) -> LocalDask:
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    log = open(log_dir / "scheduler.log", "wb")
    sched = subprocess.Popen(
        [*dask_command(), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
        cwd=ROOT,
    )
    cluster = LocalDask(address, sched, log_dir=log_dir)
    try:
        for i in range(workers):
            cluster.start_worker(f"w{i}")
        cluster.wait_for_workers(workers)
    except BaseException:
        cluster.stop()
        raise
    return cluster


@pytest.fixture
def local_dask(tmp_path_factory):
    """A scheduler and two workers of this test's own (a test may kill them)."""
    cluster = start_local_dask(tmp_path_factory.mktemp("dask"))
    yield cluster
    cluster.stop()


@pytest.fixture(scope="session")
def ci_scheduler():
    """The address of the cluster .ci/run started, or a skip saying how to get one."""
    address = os.environ.get(SCHEDULER_ENV)
    if not address:
        pytest.skip(
            f"${SCHEDULER_ENV} is unset: .ci/run starts a Dask scheduler and two workers and exports it "
            f"(the tests on their own cluster run without it)"
        )
    return address


@pytest.fixture(scope="session")
def small(tmp_path_factory) -> Path:
    """A scenario whose missions take about a second each and differ from seed to seed."""
    folder = tmp_path_factory.mktemp("scenario")
    return write_scenario(
        folder,
        name="small",
        width=5,
        height=5,
        targets=((4, 4), (0, 4)),
        true_gen=0.08,
        true_agg=0.3,
        failure_level=4,
        failure_cost=200,
    )
