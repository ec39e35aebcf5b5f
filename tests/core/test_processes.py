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


def test_a_helper_answers_what_the_function_answers_and_a_failure_is_none(tmp_path):
    # no sleeps: a request holds its helper until the test opens its gate (a file), and an answer's
    # arrival is awaited on the helper's pipe, so nothing depends on how fast the machine is
    out = run(f"""
        import os, time
        from pathlib import Path
        from twinguard.verifier.core.processes import Helpers, can_fork_helpers
        assert can_fork_helpers()
        GATES = Path({str(tmp_path)!r})
        def fn(x, gate=None):
            if x == "boom":
                raise ValueError("no")
            while gate is not None and not (GATES / gate).exists():
                time.sleep(0.005)
            return (x * 2, os.getpid())
        def arrived(h, key):
            helper = next(w for w in h._helpers if w.key == key)
            assert helper.conn.poll(60), "no answer within a minute"
        h = Helpers(fn, 2)
        assert h.submit("a", 21, "go") and h.submit("b", 5, "go")
        assert not h.submit("c", 1)                    # both busy
        assert h.submit("a", 21, "go")                 # a key already submitted is not sent again
        (GATES / "go").touch()
        (a, pa), (b, pb) = h.take("a"), h.take("b")
        assert (a, b) == (42, 10) and os.getpid() not in (pa, pb) and pa != pb
        assert h.take("a") is None and h.take("never") is None
        assert h.submit("x", "boom") and h.take("x") is None
        assert h.submit("late", 4)
        arrived(h, "late")
        assert h.submit("other", 3)                    # the answer that arrived meanwhile is kept
        assert "late" in h._ready and not any(w.key == "late" for w in h._helpers)
        assert h.take("late")[0] == 8 and h.take("other")[0] == 6
        assert h.cpu_seconds() >= 0.0
        victim = h._helpers[0]
        assert h.submit("dies", 1, "never") and victim.key == "dies"   # still at it when killed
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
