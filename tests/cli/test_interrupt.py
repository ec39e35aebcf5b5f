"""Ctrl-C on a monitor waiting for its observation stream (issue 24, item 14): a real ``twinguard
monitor --observations -`` process blocked on an empty pipe gets SIGINT and stops at once -- Storm's
model build had re-installed Python's SIGINT handler with SA_RESTART, so the read restarted and
the interrupt waited for the next line -- and says how to resume the mission."""

from __future__ import annotations

import json
import shlex
import signal
import subprocess
import sys
import time

import pytest

from tests.support import write_scenario

LIVENESS_SECONDS = 120  # a process that is not gone by then ignored the interrupt (not a timing claim)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_scenario(tmp_path_factory.mktemp("sigint"), name="tiny", true_gen=0.05, true_agg=0.1)


def _wait_for_records(log, n: int, proc, errors) -> None:
    """Until the log holds ``n`` complete records (the monitor then waits on the stream)."""
    deadline = time.monotonic() + LIVENESS_SECONDS
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"the monitor ended early: {errors.read_text()}")
        if log.is_file() and log.read_bytes().count(b"\n") >= n:
            return
        time.sleep(0.1)
    raise AssertionError("the monitor did not log its first step")


def test_ctrl_c_interrupts_a_monitor_waiting_on_its_stream_and_says_how_to_resume(tiny, tmp_path):
    log = tmp_path / "m" / "mission.jsonl"
    errors = tmp_path / "stderr.txt"
    with errors.open("w") as err_file:
        proc = subprocess.Popen(
            [sys.executable, "-m", "twinguard", "monitor", tiny, "--observations", "-", "--no-html", "--log", log],
            stdin=subprocess.PIPE,  # kept open and empty (never closed before the end): the read blocks
            stdout=subprocess.DEVNULL,
            stderr=err_file,
        )
        try:
            _wait_for_records(log, 2, proc, errors)  # the header and t = 0: the model was built, Storm ran
            time.sleep(0.5)  # into the read itself
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=LIVENESS_SECONDS)
            except subprocess.TimeoutExpired:
                pytest.fail("SIGINT did not interrupt the monitor's blocking read of its stream")
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            proc.stdin.close()
    err = errors.read_text()
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    again = f"twinguard monitor {shlex.quote(str(tiny))} --resume --log {shlex.quote(str(log))}"
    assert f"interrupted after step t=0, which the log keeps; resume with: {again}" in err, err
    assert "the same observations on stdin" in err
    records = [json.loads(x) for x in log.read_text().splitlines()]
    assert [r["kind"] for r in records] == ["header", "step"]


def test_storm_builds_leave_sigint_interrupting_reads(tiny, tmp_path):
    """In-process: after a parametric build, a SIGINT during a blocking read raises KeyboardInterrupt
    (the read is not restarted)."""
    code = f"""
import os, signal, sys, threading
from twinguard.generator import load_scenario, write_model
from twinguard.verifier import storm
prism, _ = write_model(load_scenario({str(tiny)!r}), {str(tmp_path)!r})
storm.build(prism, stochastic_by_construction=True)
r, w = os.pipe()
threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT)).start()
try:
    os.read(r, 1)
except KeyboardInterrupt:
    print("interrupted")
"""
    try:
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=LIVENESS_SECONDS)
    except subprocess.TimeoutExpired:
        pytest.fail("after a Storm build, SIGINT no longer interrupts a blocking read")
    assert done.stdout.strip() == "interrupted", done.stderr
