"""Per-step re-verification: naive (render + parse + build + check + certify) against incremental
(instantiate the parametric model built once + check + certify), side by side in one run.

    python benchmarks/reverify.py [--repeats 7] [--large-only | --default-only]

Prints the median seconds per step of each path and their ratio, for the default scenario and a
larger grid. The q values drift as a posterior would (one Bernoulli trial a step).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import stormpy

from twinguard.generator import load_scenario, parse_scenario, render_model, write_model
from twinguard.verifier import storm
from twinguard.verifier.core.risk import Beta, estimate
from twinguard.verifier.planning import Checker
from twinguard.verifier.storm import build

LARGE = """[scenario]
name = "large_grid"
model = "uav_delivery"
[grid]
width = 20
height = 20
start = [0, 0]
targets = [[15, 4], [3, 17], [19, 19]]
no_fly = [[8, 0], [8, 1], [8, 2], [8, 3], [8, 4], [8, 5], [12, 14], [12, 15], [12, 16], [12, 17], [12, 18], [12, 19]]
[damage]
initial = [2, 2]
failure_level = 8
[manoeuvres.gentle]
parameter = "q_gen"
cost = 25
[manoeuvres.aggressive]
parameter = "q_agg"
cost = 10
[failure]
cost = 10000
[parameters.q_gen]
prior = { alpha = 2, beta = 66 }
[parameters.q_agg]
prior = { alpha = 2, beta = 20 }
"""


def valuations(steps: int) -> list[dict[str, float]]:
    gen, agg = Beta(2, 66), Beta(2, 20)
    out = []
    for t in range(steps):
        if t % 2:
            gen = gen.update(int(t % 7 == 0))
        else:
            agg = agg.update(int(t % 5 == 0))
        out.append({"q_gen": estimate(gen, "cvar"), "q_agg": estimate(agg, "cvar")})
    return out


def naive_step(scenario, q, workdir: Path) -> dict:
    t0 = time.perf_counter()
    text = render_model(scenario)
    path = workdir / "naive.prism"
    path.write_text(text)
    t1 = time.perf_counter()
    # the naive path as stormpy offers it: parse, substitute the constants, build a float model
    prog = storm.define_constants(storm.parse_program(path), {k: repr(v) for k, v in q.items()}, str(path))
    model = stormpy.build_model(prog, options=stormpy.BuilderOptions(build_full=True))
    t2 = time.perf_counter()
    Checker(prog).analyse(model, 0.9)
    t3 = time.perf_counter()
    return {"render": t1 - t0, "prepare": t2 - t1, "check": t3 - t2, "step": t3 - t0}


def incremental_step(built, checker, q) -> dict:
    t0 = time.perf_counter()
    mdp = built.instantiate(q)
    t1 = time.perf_counter()
    checker.analyse(mdp, 0.9)
    t2 = time.perf_counter()
    return {"render": 0.0, "prepare": t1 - t0, "check": t2 - t1, "step": t2 - t0}


def bench(scenario, repeats: int) -> dict:
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        prism, _ = write_model(scenario, work)
        t0 = time.perf_counter()
        built = build(prism, stochastic_by_construction=True)
        parametric_build = time.perf_counter() - t0
        checker = Checker(built.program)
        qs = valuations(repeats)
        naive, inc = [], []
        for i, q in enumerate(qs):  # interleaved, so both paths see the same machine state
            naive.append(naive_step(scenario, q, work))
            inc.append(incremental_step(built, checker, q))
            print(
                f"  {scenario.name}: step {i + 1}/{repeats}  naive {naive[-1]['step']:.3f} s  "
                f"incremental {inc[-1]['step']:.3f} s",
                file=sys.stderr,
                flush=True,
            )
    med = lambda rows, k: statistics.median(r[k] for r in rows)
    return {
        "scenario": scenario.name,
        "states": built.size["states"],
        "parametric_build": parametric_build,
        "naive": {k: med(naive, k) for k in naive[0]},
        "incremental": {k: med(inc, k) for k in inc[0]},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--default-only", action="store_true")
    g.add_argument("--large-only", action="store_true")
    args = ap.parse_args()
    scenarios = []
    if not args.large_only:
        scenarios.append(load_scenario(None))
    if not args.default_only:
        scenarios.append(parse_scenario(LARGE, "large_grid.toml"))
    rows = [bench(s, args.repeats) for s in scenarios]
    print(
        "median seconds per re-verification step (prepare = parse + build for naive, instantiate for "
        "incremental; check = checks + schedulers + certificate, the same work on both paths)"
    )
    print(
        f"{'scenario':12s} {'states':>7s} {'pbuild':>7s} | {'naive: render':>13s} {'prepare':>8s} {'check':>7s} "
        f"{'step':>7s} | {'incr.: prepare':>14s} {'check':>7s} {'step':>7s} | {'prep ratio':>10s} {'step ratio':>10s}"
    )
    for r in rows:
        n, i = r["naive"], r["incremental"]
        print(
            f"{r['scenario']:12s} {r['states']:7d} {r['parametric_build']:7.2f} | {n['render']:13.4f} "
            f"{n['prepare']:8.3f} {n['check']:7.3f} {n['step']:7.3f} | {i['prepare']:14.4f} {i['check']:7.3f} "
            f"{i['step']:7.3f} | {(n['render'] + n['prepare']) / i['prepare']:9.0f}x {n['step'] / i['step']:9.1f}x"
        )


if __name__ == "__main__":
    main()
