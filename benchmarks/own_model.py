"""The engine on a PRISM model and on the scenario path, side by side, against the storm planner
(issue 25): the same loop flies ``twinguard monitor uav_delivery`` (the scenario path), the
scenario's generated ``uav_delivery.prism`` as a PRISM model (its priors as --posterior, its true q
as --true-param, its threshold) and the bundled rover (models/rover.prism with models/rover.toml,
products of parameters in its fast drives), each with the engine (its fast path and certified
solves) and with ``--planner storm``, in one process.

    python benchmarks/own_model.py [--steps 30] [--seed 3] [--repeat 1]

Per mission: the build (render, parse, build, the learning rule read off the model, the engine's
arrays), and per planned step the decision time (observe + update + estimate + decision, as
benchmarks/monitor.py counts it): its median and p95 in ms and in sparse mat-vecs (``A @ x`` with
the model's instantiated matrix at the first step's estimates, timed here: the unit of a numpy
sweep on this machine and this model); the mission's CPU seconds (this process's and the engine's
helper processes'); how many planned steps stood where the storm planner's mission stood with its
estimates (``same``); and the engine's solves by route (certified policy iteration, Storm).
``engine_vi`` is the engine with its certified solves off (``Engine.certifying`` False): Storm's
value iteration at every estimate, computed ahead by its helper processes where it can -- what
the engine did on a model with products of parameters before they were certified. The
ratios storm / engine are per model. ``--repeat N`` flies every mission N times, interleaved (the
machine's load moves single runs), and reports the run with the median mission CPU. The last line
of stdout is the JSON of every measurement."""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))

from monitor import spmv_ms, spread, step_ms  # noqa: E402  (benchmarks/monitor.py: one definition of each)

from twinguard.generator import load_scenario, write_model  # noqa: E402
from twinguard.verifier.api.mission import Mission  # noqa: E402
from twinguard.verifier.core.missionlog import read_log  # noqa: E402

# the engine, the engine with Storm's value iteration at every estimate (its solves before they
# were certified on this model: ``Engine.certifying`` off, Storm's values computed ahead by its
# helper processes), and the storm planner
PLANNERS = ("engine", "engine_vi", "storm")


def fly(m: Mission, planner: str, steps: int, seed: int, log: Path, true_q: dict, threshold) -> dict:
    eng = m.model.engine
    stats0, h0 = dict(eng.stats), eng.helper_cpu_seconds()
    settings = m.settings(
        seed=seed, steps=steps, true_q=dict(true_q), threshold=threshold, planner=planner.removesuffix("_vi")
    )
    certifying = eng.certifying
    eng.certifying = certifying and planner != "engine_vi"
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        m.fly(settings, log=log, policy_maps=False)
    finally:
        eng.certifying = certifying
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0 + eng.helper_cpu_seconds() - h0
    rows = [r for r in read_log(log)[1] if r.get("plan")]
    return {
        "records": rows,
        "steps": len(rows),
        "step_ms": spread([step_ms(r) for r in rows]),
        "mission_s": seconds,
        "mission_cpu_s": cpu,
        "solves": {k: eng.stats[k] - stats0.get(k, 0) for k in eng.stats},
        "load": os.getloadavg()[0],
    }


def same(records: list[dict], baseline: list[dict]) -> int:
    at = {r["t"]: (r["state"], r["estimates"]) for r in baseline}
    return sum(at.get(r["t"]) == (r["state"], r["estimates"]) for r in records)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="twinguard-bench-own-"))
    s = load_scenario("uav_delivery")
    prism, _ = write_model(s, work / "generated")
    priors = {n: (p.prior.alpha, p.prior.beta) for n, p in s.parameters.items()}
    uav = (s.true_values(), s.verify.threshold)
    targets = {
        "rover.prism (twin file)": (
            lambda: Mission(
                ROOT / "models" / "rover.prism", folder=work / "rover", force=True, twin=ROOT / "models" / "rover.toml"
            ),
            ({}, None),
        ),
        "uav_delivery.prism (PRISM model)": (
            lambda: Mission(prism, folder=work / "prism", force=True, posteriors=priors),
            uav,
        ),
        "uav_delivery (scenario)": (lambda: Mission(s, folder=work / "scenario", force=True), uav),
    }
    built: dict[str, tuple[Mission, float]] = {}
    for name, (make, _) in targets.items():
        t0 = time.perf_counter()
        m = make()
        _ = m.model.engine  # the engine's arrays (probes of the instantiator)
        built[name] = (m, time.perf_counter() - t0)
    runs: dict[str, dict[str, list[dict]]] = {name: {p: [] for p in PLANNERS} for name in targets}
    for i in range(max(1, a.repeat)):  # interleaved: a change of the machine's load hits every mission alike
        for name, (_, (true_q, threshold)) in targets.items():
            m = built[name][0]
            for p in PLANNERS:
                log = m.folder / f"{p}-{i}.jsonl"
                runs[name][p].append(fly(m, p, a.steps, a.seed, log, true_q, threshold))
    out = {}
    for name, by in runs.items():
        m, build_s = built[name]
        pick = {p: sorted(rs, key=lambda r: r["mission_cpu_s"])[len(rs) // 2] for p, rs in by.items()}
        q = {k: float(v) for k, v in pick["storm"]["records"][0]["estimates"].items()}
        unit = spmv_ms(m.model, q)
        row = {"states": m.model.size["states"], "build_s": build_s, "spmv_ms": unit}
        for p, r in pick.items():
            row[p] = {k: v for k, v in r.items() if k != "records"}
            row[p]["step_spmv"] = {k: r["step_ms"][k] / unit for k in ("median", "p95")}
        for p in PLANNERS[:-1]:
            row[p]["same_steps"] = same(pick[p]["records"], pick["storm"]["records"])
        row["storm_over_engine"] = {
            "step_median": pick["storm"]["step_ms"]["median"] / pick["engine"]["step_ms"]["median"],
            "step_p95": pick["storm"]["step_ms"]["p95"] / pick["engine"]["step_ms"]["p95"],
            "mission_cpu": pick["storm"]["mission_cpu_s"] / pick["engine"]["mission_cpu_s"],
            "mission_cpu_engine_vi": pick["storm"]["mission_cpu_s"] / pick["engine_vi"]["mission_cpu_s"],
        }
        out[name] = row
    show(out)
    print(json.dumps({"seed": a.seed, "steps": a.steps, "repeat": a.repeat, "models": out}))


def show(out: dict) -> None:
    print(
        f"{'mission':33s} {'states':>7s} {'planner':>9s} {'steps':>5s} {'step ms med/p95':>16s} "
        f"{'A@x med/p95':>12s} {'CPU s':>6s} {'same':>5s} {'solves cert/storm':>17s}"
    )
    for name, row in out.items():
        for p in PLANNERS:
            r = row[p]
            sm, sv = r["step_ms"], r["step_spmv"]
            solves = f"{r['solves']['certified']}/{r['solves']['storm']}" if p != "storm" else "-"
            print(
                f"{name if p == 'engine' else '':33s} {row['states'] if p == 'engine' else '':>7} {p:>9s} "
                f"{r['steps']:5d} {sm['median']:7.2f}/{sm['p95']:<8.2f} {sv['median']:5.0f}/{sv['p95']:<6.0f} "
                f"{r['mission_cpu_s']:6.2f} {r.get('same_steps', ''):>5} {solves:>17s}"
            )
    print(
        f"\n{'storm / engine':33s} {'step median':>11s} {'step p95':>9s} {'mission CPU':>11s} "
        f"{'(engine_vi)':>11s} {'A@x ms':>8s}"
    )
    for name, row in out.items():
        x = row["storm_over_engine"]
        print(
            f"{name:33s} {x['step_median']:10.1f}x {x['step_p95']:8.1f}x {x['mission_cpu']:10.1f}x "
            f"{x['mission_cpu_engine_vi']:10.1f}x {row['spmv_ms']:8.4f}"
        )


if __name__ == "__main__":
    main()
