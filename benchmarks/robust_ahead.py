"""A robust step's plans with the value iteration on the states ahead against the whole model, at
states of the paper-scale model with and without damage (one process, CPU seconds per plan pair).

    python benchmarks/robust_ahead.py [--size paper] [--states 4]

For each picked state (the initial one, then states with more damage or fewer targets left): the
share of states ahead, the CPU seconds of the penalty and the safest plan (RobustPlanner.plan,
certified on their chains) on each route, and whether they chose the same row at the state with
overlapping certified bounds. The last line is the JSON of the rows.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import monitor as bm

from twinguard.verifier.monitor import priors_of
from twinguard.verifier.monitor.plan import robust_planner
from twinguard.verifier.planning._robust_box import credible_box


def _pair(planner, box, s, ahead) -> tuple[float, list]:
    planner._last = None  # each route solves its own safety optimum
    c0 = time.process_time()
    plans = [planner.plan(box, mode=m, state=s, on_chain=True, ahead=ahead) for m in ("penalty", "safety")]
    return time.process_time() - c0, plans


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="paper")
    ap.add_argument("--states", type=int, default=4)
    a = ap.parse_args()
    scenario = bm.scaled_scenario(a.size)
    with tempfile.TemporaryDirectory() as d:
        mm, _ = bm.prepare(scenario, Path(d), 5_000_000)
        planner = robust_planner(mm)
        eng = mm.engine
        box = credible_box(priors_of(scenario, mm.parameters), 0.9, mm.built.ranges)
        live = np.flatnonzero(~eng.am.done)
        # candidates: the initial state, then states spread over the sizes of their states ahead
        rng = np.random.default_rng(0)
        picks = [int(mm.init)] + [int(s) for s in rng.choice(live, size=60, replace=False)]
        shares = {s: int(eng.ahead(s).sum()) / len(live) for s in picks}
        order = sorted(set(picks[1:]), key=lambda s: shares[s])
        chosen = [picks[0]] + [order[int(i)] for i in np.linspace(0, len(order) - 1, a.states - 1)]
        rows = []
        for s in chosen:
            ahead = eng.ahead(s)
            t_whole, whole = _pair(planner, box, s, None)
            t_ahead, mine = _pair(planner, box, s, ahead)
            same = all(int(x.rows[s]) == int(y.rows[s]) for x, y in zip(mine, whole))
            overlap = all(
                x.safety.lower <= y.safety.upper and y.safety.lower <= x.safety.upper for x, y in zip(mine, whole)
            )
            row = {
                "state": mm.valuation(s),
                "ahead_share": shares[s],
                "cpu_s_whole": t_whole,
                "cpu_s_ahead": t_ahead,
                "whole_over_ahead": t_whole / t_ahead,
                "same_rows": same,
                "bounds_overlap": overlap,
            }
            rows.append(row)
            print(
                f"state {row['state']}: ahead {shares[s]:.3f} of the states; CPU s whole {t_whole:.2f}, "
                f"ahead {t_ahead:.2f} ({t_whole / t_ahead:.1f}x); same rows {same}, bounds overlap {overlap}",
                file=sys.stderr,
            )
    print(json.dumps({"size": a.size, "states": int(mm.size["states"]), "rows": rows}))


if __name__ == "__main__":
    main()
