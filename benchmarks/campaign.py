"""Campaign throughput in one process: the same seeded campaign with the engine and with the storm
planner, one after the other in one run.

    python benchmarks/campaign.py [--scenario models/paper_cvar.toml] [--runs 4] [--seed 0]
                                  [--planners engine,storm]

Each planner flies ``--runs`` missions (seeds seed .. seed + runs - 1) through the campaign runner
in this process (``twinguard.verifier.campaign.runner.fly_all`` without a cluster: the driver's
model is the worker's, as ``twinguard campaign`` without workers does), into a fresh folder, after
the model is built (its build is not timed). Reported per planner: missions per minute of wall time
and per minute of this process's CPU time (where Storm and numpy run: other load on the machine
inflates wall time much more than CPU time), the mean steps per mission and the 1-minute load
average at its end; then each ratio storm / engine (> 1: the engine is faster). The last line of
stdout is the JSON of every measurement; progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twinguard.generator import load_scenario  # noqa: E402
from twinguard.verifier.campaign.runner import Campaign, fly_all  # noqa: E402
from twinguard.verifier.monitor import MonitorOptions  # noqa: E402


def measure(scenario, planner: str, runs: int, seed: int, folder: Path) -> dict:
    """One campaign of ``runs`` missions on ``planner``: its throughput."""
    t0 = time.perf_counter()
    c = Campaign(scenario, MonitorOptions(planner=planner), runs, seed, folder, 2_000_000)
    setup = time.perf_counter() - t0
    print(f"[{scenario.name}] {planner}: model built in {setup:.1f} s; flying {runs} missions ...", file=sys.stderr)
    t0, c0 = time.perf_counter(), time.process_time()
    (result,) = fly_all([c], None)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    steps = [e.get("steps") or 0 for e in result.doc.get("missions", [])]
    return {
        "planner": planner,
        "missions": runs,
        "wall_s": wall,
        "cpu_s": cpu,
        "missions_per_minute": 60.0 * runs / wall,
        "missions_per_cpu_minute": 60.0 * runs / cpu,
        "mean_steps": sum(steps) / len(steps) if steps else None,
        "setup_s": setup,
        "exit_code": result.exit_code,
        "load": os.getloadavg()[0],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "models" / "paper_cvar.toml"))
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--planners", default="engine,storm")
    a = ap.parse_args()
    scenario = load_scenario(Path(a.scenario))
    planners = [p.strip() for p in a.planners.split(",") if p.strip()]
    rows = {}
    with tempfile.TemporaryDirectory() as d:
        for planner in planners:
            rows[planner] = measure(scenario, planner, a.runs, a.seed, Path(d) / planner)
    print(f"\n{scenario.name}: {a.runs} missions per planner (seeds {a.seed}..{a.seed + a.runs - 1}), in process")
    head = f"{'missions/min':>12s} {'per CPU min':>11s} | {'wall s':>7s} {'CPU s':>7s}"
    print(f"  {'planner':8s} | {head} | steps | load")
    for r in rows.values():
        print(
            f"  {r['planner']:8s} | {r['missions_per_minute']:12.1f} {r['missions_per_cpu_minute']:11.1f} | "
            f"{r['wall_s']:7.1f} {r['cpu_s']:7.1f} | {r['mean_steps'] or 0:5.1f} | {r['load']:4.1f}"
        )
    ratios = {}
    if "engine" in rows and "storm" in rows:
        e, s = rows["engine"], rows["storm"]
        ratios = {"wall": s["wall_s"] / e["wall_s"], "cpu": s["cpu_s"] / e["cpu_s"]}
        print(f"  storm / engine: {ratios['wall']:.1f}x wall, {ratios['cpu']:.1f}x CPU")
    print(json.dumps({"scenario": scenario.name, "runs": a.runs, "seed": a.seed, "planners": rows, "ratios": ratios}))


if __name__ == "__main__":
    main()
