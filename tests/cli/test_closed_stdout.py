"""A reader that closes stdout early (``twinguard scenarios | head -1``) is not an interrupt: the
command ends quietly -- no ``error: interrupted``, no Python ``Exception ignored ... BrokenPipeError``
at exit -- with exit 141 (128 + SIGPIPE), whether the write that failed was a command's result, its
help or ``--version``. Each run writes into a real pipe whose reading end is already closed, so the
first write fails, as it does once ``head`` has gone."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from twinguard.verifier.cli._common import CLOSED_STDOUT


def _into_a_closed_pipe(args: list[str], cwd) -> subprocess.CompletedProcess:
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the first line
    try:
        return subprocess.run(
            [sys.executable, "-m", "twinguard", *args],
            stdout=write_end,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            text=True,
            cwd=cwd,
            timeout=300,
        )
    finally:
        os.close(write_end)


@pytest.mark.parametrize(
    "args",
    [["scenarios"], ["scenarios", "--json"], ["--version"], ["--help"], ["monitor", "--help"]],
    ids=lambda a: " ".join(a),
)
def test_a_closed_stdout_ends_the_command_quietly(args, tmp_path):
    r = _into_a_closed_pipe(args, tmp_path)
    assert r.returncode == CLOSED_STDOUT == 141, r.stderr
    assert r.stderr == ""  # neither "error: interrupted" nor "Exception ignored in: ... BrokenPipeError"


def test_a_command_that_wrote_its_files_and_then_lost_its_reader(tmp_path):
    # generate writes NAME.prism and NAME.props, then prints its JSON into the closed pipe
    r = _into_a_closed_pipe(["generate", "uav_delivery", "-o", str(tmp_path / "g"), "--json"], tmp_path)
    assert r.returncode == 141 and r.stderr == "", r.stderr
    assert (tmp_path / "g" / "uav_delivery.prism").is_file()


def test_an_open_stdout_still_gets_everything(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "twinguard", "scenarios"], capture_output=True, text=True, cwd=tmp_path, timeout=300
    )
    assert r.returncode == 0 and "uav_delivery" in r.stdout and r.stderr == ""
