"""What an explanation costs ``twinguard verify`` on the paper's mission, in one process.

    python benchmarks/explain.py [--repeats 3] [--thresholds 0.9,0.947,0.99]

For each threshold p the paper's mission (models/paper_cvar.toml, CVaR estimates) is verified
``--repeats`` times with the explanation and as many times without (``VerifyOptions(explain=
False)``, i.e. ``--no-explain``), alternating; printed are the medians of verify's own total
(timings.total, the build included) and of the explanation's cost (timings.explain), and the
explanation's parts (chain, paths, critical states, witness). At p = 0.9 the verdict holds (no
witness), at 0.947 the min-cost scheduler's 0.946743 is violated while Pmax 0.948353 is not (a
witness for the scheduler), at 0.99 no scheduler reaches p (a witness for every scheduler).
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from twinguard.generator import load_scenario
from twinguard.generator.scenario import models_dir
from twinguard.verifier.planning import VerifyOptions, verify_scenario


def once(p: float, explain: bool) -> tuple[float, dict]:
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        report = verify_scenario(
            load_scenario(models_dir() / "paper_cvar.toml"), Path(d), VerifyOptions(threshold=p, explain=explain)
        )
        wall = time.perf_counter() - t0
        parts = json.loads((Path(d) / "explanation.json").read_text())["timings"] if explain else {}
    return wall, {**report["timings"], **{f"explain.{k}": v for k, v in parts.items()}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--thresholds", default="0.9,0.947,0.99")
    args = ap.parse_args()
    once(0.9, True)  # warm the imports and caches
    for p in (float(x) for x in args.thresholds.split(",")):
        runs = {True: [], False: []}
        for _ in range(args.repeats):
            for explain in (True, False):
                runs[explain].append(once(p, explain))
        med = lambda rows, key: statistics.median(r[1].get(key, 0.0) for r in rows)
        wall = {e: statistics.median(r[0] for r in rows) for e, rows in runs.items()}
        print(
            f"p = {p:g}: verify wall {wall[True]:.2f} s with the explanation, {wall[False]:.2f} s without; "
            f"timings.explain {med(runs[True], 'explain'):.3f} s (chain {med(runs[True], 'explain.chain'):.3f}, "
            f"paths {med(runs[True], 'explain.paths'):.3f}, critical {med(runs[True], 'explain.critical'):.3f}, "
            f"witness {med(runs[True], 'explain.witness'):.3f}); verify's own total {med(runs[False], 'total'):.2f} s"
        )


if __name__ == "__main__":
    main()
