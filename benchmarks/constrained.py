"""Constrained planning cost vs model size: HiGHS on the occupation-measure LP against twinguard's
Pareto-vertex search (Storm weighted-sum checks + occupation-measure mixing), side by side.

    python benchmarks/constrained.py [--lp-time-limit 300] [--sizes 6,10,14,20]

For each UAV grid (n x n, three targets) at the prior CVaR estimates, the threshold is set halfway
between the min-cost scheduler's safety and Pmax (where the optimum randomises).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from twinguard.generator import parse_scenario, write_model
from twinguard.verifier.planning import Checker, Solver
from twinguard.verifier.planning._lp import solve_lp
from twinguard.verifier.storm import build

TEMPLATE = """[scenario]
name = "grid{n}"
model = "uav_delivery"
[grid]
width = {n}
height = {n}
start = [0, 0]
targets = [[{a}, 1], [1, {b}], [{c}, {c}]]
[damage]
initial = [2, 2]
[manoeuvres.gentle]
parameter = "q_gen"
cost = 25
[manoeuvres.aggressive]
parameter = "q_agg"
cost = 10
[failure]
cost = 10000
[parameters.q_gen]
prior = {{ alpha = 2, beta = 66 }}
[parameters.q_agg]
prior = {{ alpha = 2, beta = 20 }}
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lp-time-limit", type=float, default=300.0)
    ap.add_argument("--sizes", default="4,6,10,14,20")
    args = ap.parse_args()
    rows = []
    for n in (int(x) for x in args.sizes.split(",")):
        s = parse_scenario(TEMPLATE.format(n=n, a=n - 2, b=n - 2, c=n - 1), f"grid{n}.toml")
        with tempfile.TemporaryDirectory() as d:
            prism, _ = write_model(s, Path(d))
            built = build(prism, stochastic_by_construction=True)
        mdp = built.instantiate({"q_gen": 0.057708, "q_agg": 0.174518})
        checker = Checker(built.program)
        a = checker.analyse(mdp, 0.5)
        p = (a.scheduler_safety.value + a.max_safety.lower) / 2
        print(
            f"grid {n}x{n}: {mdp.nr_states} states, {mdp.nr_choices} choices, p = {p:.6f}", file=sys.stderr, flush=True
        )
        t0 = time.perf_counter()
        solver = Solver(mdp, built.program, checker.spec)
        res = solver.solve(p, pmax=a.max_safety, use_lp=False)
        t_lagrange = time.perf_counter() - t0
        print(f"  twinguard {t_lagrange:.2f} s; HiGHS LP ...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        try:
            lp = solve_lp(solver.pm, min(p + 1e-9, res.safest.safety), res.safest.probs, time_limit=args.lp_time_limit)
            lp_value = lp[0] if lp else float("nan")
        except TimeoutError:
            lp_value = float("nan")
        t_lp = time.perf_counter() - t0
        rows.append(
            (
                n,
                mdp.nr_states,
                mdp.nr_choices,
                t_lagrange,
                res.timings.get("multi", 0.0),
                t_lp,
                res.optimal.cost,
                res.multi_value,
                lp_value,
                res.certificate.ok,
            )
        )
        print(f"  HiGHS LP {t_lp:.2f} s", file=sys.stderr, flush=True)
    print(
        f"{'grid':>5s} {'states':>8s} {'choices':>8s} {'twinguard s':>11s} {'(multi s)':>9s} {'HiGHS LP s':>10s} "
        f"{'ratio':>7s} {'optimum':>12s} {'multi()':>12s} {'LP value':>12s} cert"
    )
    for n, S, R, tl, tm, tlp, opt, multi, lpv, ok in rows:
        lp_time = f"{tlp:10.2f}" if lpv == lpv else f"{'>' + format(tlp, '.0f'):>10s}"
        print(
            f"{n:>5d} {S:8d} {R:8d} {tl:11.2f} {tm:9.2f} {lp_time} {tlp / tl:6.1f}x {opt:12.4f} "
            f"{(multi if multi is not None else float('nan')):12.4f} {lpv:12.4f} {'ok' if ok else 'FAIL'}"
        )


if __name__ == "__main__":
    main()
