"""Helper processes (twinguard.verifier.core.processes.Helpers): a value is the function's, a failure only loses the
head start. The helpers are forked in a fresh interpreter, as a monitor forks them: a test process
may hold other threads (a Dask client's), and those forbid the fork."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run(script: str) -> str:
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(script)], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_a_helper_answers_what_the_function_answers_and_a_failure_is_none():
    out = run("""
        import os, time
        from twinguard.verifier.core.processes import Helpers, can_fork_helpers
        assert can_fork_helpers()
        def fn(x, wait=0.0):
            if x == "boom":
                raise ValueError("no")
            time.sleep(wait)
            return (x * 2, os.getpid())
        h = Helpers(fn, 2)
        assert h.submit("a", 21, 0.5) and h.submit("b", 5, 0.5)
        assert not h.submit("c", 1)                    # both busy
        (a, pa), (b, pb) = h.take("a"), h.take("b")
        assert (a, b) == (42, 10) and os.getpid() not in (pa, pb) and pa != pb
        assert h.take("a") is None and h.take("never") is None
        assert h.submit("x", "boom") and h.take("x") is None
        assert h.submit("late", 4)
        time.sleep(0.5)
        assert h.submit("other", 3)                    # the answer that arrived meanwhile is kept
        assert h.take("late")[0] == 8 and h.take("other")[0] == 6
        assert h.cpu_seconds() >= 0.0
        victim = h._helpers[0]
        assert h.submit("dies", 1, 30.0) and victim.key == "dies"     # still at it when killed
        victim.proc.kill(); victim.proc.join()
        assert h.take("dies") is None and len(h._helpers) == 1      # the other one goes on
        assert h.submit("next", 2) and h.take("next")[0] == 4
        h.close()
        assert not h.submit("closed", 1)
        print("ok")
    """)
    assert out.strip() == "ok"


def test_no_helpers_beside_another_thread():
    out = run("""
        import threading
        from twinguard.verifier.core.processes import Helpers, can_fork_helpers
        stop = threading.Event()
        t = threading.Thread(target=stop.wait); t.start()
        try:
            print(can_fork_helpers(), Helpers(lambda x: x, 2).submit("k", 1))
        finally:
            stop.set(); t.join()
    """)
    assert out.split() == ["False", "False"]
