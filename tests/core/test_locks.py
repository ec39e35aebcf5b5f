"""One writer per run folder (issue 24, item 3), with real processes: a folder held by one process is
refused to another, naming the holder; the lock dies with its holder (a killed holder's lock file is
taken over); it is re-entrant within a process and not inherited by a forked child."""

from __future__ import annotations

import json
import os
import signal
import time

import pytest

from twinguard.verifier.core.errors import InUseError
from twinguard.verifier.core.files import LOCK, prepare_run_folder
from twinguard.verifier.core.locks import hold, holder_of

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")


def child_holding(folder, then=None):
    """A forked child that holds ``folder`` until killed (or runs ``then()`` while holding it and
    exits); returns its pid once it holds the folder."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            os.close(r)
            with hold(folder):
                os.write(w, b"x")
                if then is None:
                    while True:
                        time.sleep(60)
                code = then()
        finally:
            os._exit(code)
    os.close(w)
    assert os.read(r, 1) == b"x"
    os.close(r)
    return pid


def reap(pid, sig=signal.SIGKILL):
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        pass
    return os.waitpid(pid, 0)[1]


def test_a_held_folder_is_refused_naming_the_holder(tmp_path):
    folder = tmp_path / "run"
    pid = child_holding(folder)
    try:
        with pytest.raises(InUseError) as e:
            with hold(folder):
                pass
        assert f"{folder} is in use: process {pid} (`" in e.value.message
        assert f"kill {pid}" in e.value.hint and e.value.exit_code == 2
        assert holder_of(folder)["pid"] == pid
    finally:
        reap(pid)
    with hold(folder):  # its holder was killed: the lock died with it, the lock file is taken over
        assert holder_of(folder)["pid"] == os.getpid()
    assert not (folder / LOCK).exists()  # let go: the file goes too


def test_a_stale_lock_file_is_taken_over(tmp_path):
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / LOCK).write_text(json.dumps({"pid": 2**22 + 7, "command": "twinguard monitor", "since": "then"}))
    with hold(folder):
        assert holder_of(folder)["pid"] == os.getpid()


def test_the_lock_is_reentrant_in_a_process_and_ends_with_the_outer_hold(tmp_path):
    folder = tmp_path / "run"
    with hold(folder):
        with hold(folder):
            pass
        pid = os.fork()
        if pid == 0:  # another process: refused while the outer hold lasts
            try:
                with hold(folder):
                    os._exit(0)
            except InUseError:
                os._exit(3)
            os._exit(1)
        assert os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) == 3
    pid = child_holding(folder, then=lambda: 0)
    assert os.waitstatus_to_exitcode(reap(pid, 0)) == 0  # free again


def test_a_forked_child_does_not_keep_the_lock_of_its_parent(tmp_path):
    """The engine's helpers are forks of the monitor: one that outlives it must not hold its folder."""
    folder = tmp_path / "run"
    r, w = os.pipe()
    parent = os.fork()
    if parent == 0:  # holds the folder, forks a grandchild that lives on, then dies by SIGKILL
        try:
            os.close(r)
            with hold(folder):
                ready_r, ready_w = os.pipe()
                grandchild = os.fork()
                if grandchild == 0:  # (its code runs after the fork's hooks: its copy is closed by now)
                    os.write(ready_w, b"x")
                    time.sleep(30)
                    os._exit(0)
                os.read(ready_r, 1)
                os.write(w, str(grandchild).encode())
                os.kill(os.getpid(), signal.SIGKILL)
        finally:
            os._exit(1)
    os.close(w)
    grandchild = int(os.read(r, 32))
    os.close(r)
    reap(parent, 0)
    try:
        os.kill(grandchild, 0)  # still alive, holding a copy of everything its parent had open
        with hold(folder):
            assert holder_of(folder)["pid"] == os.getpid()
    finally:
        os.kill(grandchild, signal.SIGKILL)


def test_a_new_folder_holding_only_a_lock_file_counts_as_empty(tmp_path):
    folder = tmp_path / "run"
    with hold(folder):
        assert prepare_run_folder(folder, "monitor") == folder
    assert sorted(p.name for p in folder.iterdir()) == [".twinguard"]
