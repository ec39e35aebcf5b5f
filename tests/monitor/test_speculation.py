"""The engine's head start: while a step's solve runs here, a helper process solves the estimate
the mission reaches if the manoeuvre just decided does no damage. What a helper computes is what
this process would have: the missions are the same with helpers and without, record for record,
and so is a single solve. Run in a fresh interpreter, as a monitor runs (helpers are forked only
where no other thread runs; a test process may hold a Dask client's). Helpers compute Storm's
solves: the engine's certified solves (on a stopping model, as here) need none, so they are
switched off for this test (``certifying = False``), and a certified engine asks no helper."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = """
import json, sys
from pathlib import Path
import numpy as np
from twinguard.generator import load_scenario
from tests.support import write_scenario
from twinguard.verifier.core.missionlog import strip_volatile
from twinguard.verifier.monitor import Mission, MissionModel, MonitorOptions
from twinguard.verifier.core.processes import can_fork_helpers

folder = Path(sys.argv[1])
path = write_scenario(folder, name="spec", width=4, height=4, targets=((3, 3),), no_fly=((1, 1),), initial=(0, 0),
                      failure_level=3, prior_gen=(2, 20), prior_agg=(2, 8), threshold=0.5, true_gen=0.15,
                      true_agg=0.35, failure_cost=200)
s = load_scenario(path)
mm = MissionModel(s, folder / "work")
eng = mm.engine
assert can_fork_helpers()
assert eng.certifying and not eng.prefetch({p: 0.2 for p in mm.parameters}, int(mm.init))  # nothing to ask
eng.certifying = False  # Storm's solves, which helpers compute ahead

def fly(name, seed, **kw):
    settings = MonitorOptions(seed=seed, **kw).resolve(s, mm.parameters)
    Mission(mm, settings, folder / f"{name}.jsonl").run()
    recs = [json.loads(x) for x in (folder / f"{name}.jsonl").read_text().splitlines()]
    return [{k: v for k, v in strip_volatile(r).items() if k != "settings"} for r in recs[1:]]

helped = {}
with_helpers = {}
for seed in (1, 2, 3, 4):
    before = eng.helped
    with_helpers[seed] = fly(f"on{seed}", seed)
    helped[seed] = eng.helped - before

# one solve: prefetched, and computed here, at the same estimate and state
q = {p: 0.123 for p in mm.parameters}
target = int(mm.init)
assert eng.prefetch(q, target)
before = eng.helped
a = eng.solve(q, target)
assert eng.helped == before + 1
eng._helpers.close(); eng._helpers = None; eng.helper_count = 0
b = eng.solve(q, target)
same_solve = a.optimum == b.optimum and bool(np.array_equal(a.policy.rows, b.policy.rows))

without = {seed: fly(f"off{seed}", seed) for seed in with_helpers}

def no_guess(*args):
    raise ZeroDivisionError("a guess that fails")

mm.quiet_outcome = no_guess                   # a guess that cannot be made changes nothing either
failing = fly("failing", 1)
print(json.dumps({"helped": helped, "same_missions": all(with_helpers[k] == without[k] for k in with_helpers),
                  "same_solve": same_solve, "failing_guess_same": failing == without[1],
                  "steps": {k: len(v) for k, v in without.items()}}))
"""


def test_helpers_change_no_record_and_no_solve(tmp_path):
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(SCRIPT), str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["same_solve"]
    assert res["same_missions"]
    assert res["failing_guess_same"]
    # the helpers were used: 11 of the 29 records' solves in the run this was written with (the
    # damage here is frequent, and each damage makes the guess wrong)
    assert sum(res["helped"].values()) >= 4, res
