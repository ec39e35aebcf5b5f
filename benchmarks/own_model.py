"""The engine on a PRISM model and on the scenario path, side by side (issue 25): the same loop
flies ``twinguard monitor uav_delivery``, the scenario's generated ``uav_delivery.prism`` as a PRISM
model (its priors as --posterior, its true q as --true-param, its threshold) and the bundled rover
(models/rover.prism with models/rover.toml), each with the engine and its fast path.

    python benchmarks/own_model.py [--steps 30] [--seed 3] [--repeat 1]

Per mission: the build (render, parse, build, the learning rule read off the model), and per
planned step the decision time (observe + update + estimate + decision: the ``decision`` timing of
the log) and the Storm call after it (``background``): median and max over the planned steps; then
the medians of the step's parts (the log's timings: observe, assess -- the fast path's check of
the policy flown --, solve). ``--repeat N`` flies every mission N times, interleaved, and reports
the run with the median mission time (the machine's load moves single runs by a factor of 2-5)."""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from twinguard.generator import load_scenario, write_model
from twinguard.verifier.api.mission import Mission
from twinguard.verifier.core.missionlog import read_log
from twinguard.verifier.monitor import MonitorOptions

ROOT = Path(__file__).resolve().parent.parent


def fly(target, steps: int, seed: int, folder: Path, true_q: dict | None = None, threshold=None, **prism) -> dict:
    t0 = time.perf_counter()
    m = Mission(target, folder=folder, force=True, **prism)
    build = time.perf_counter() - t0
    settings = m.resolve(MonitorOptions(seed=seed, steps=steps, true_q=dict(true_q or {}), threshold=threshold))
    t1 = time.perf_counter()
    result = m.fly(settings)
    mission = time.perf_counter() - t1
    rows = [r for r in read_log(result.log)[1] if r.get("plan")]
    dec = [r["timings"].get("decision", 0.0) * 1e3 for r in rows]
    bg = [r["timings"].get("background", 0.0) * 1e3 for r in rows]
    parts = {
        k: statistics.median([r["timings"][k] * 1e3 for r in rows if k in r["timings"]] or [0.0])
        for k in ("observe", "assess", "solve")
    }
    return {
        "parts_ms": parts,
        "states": m.model.size["states"],
        "build_s": build,
        "steps": len(rows),
        "decision_ms": (statistics.median(dec), max(dec)),
        "background_ms": (statistics.median(bg), max(bg)) if bg else (0.0, 0.0),
        "mission_s": mission,
    }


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
    missions = {
        "uav_delivery (scenario)": lambda i: fly(s, a.steps, a.seed, work / f"scenario{i}"),
        "uav_delivery.prism (PRISM model)": lambda i: fly(
            prism,
            a.steps,
            a.seed,
            work / f"prism{i}",
            posteriors=priors,
            true_q=s.true_values(),
            threshold=s.verify.threshold,
        ),
        "rover.prism (twin file)": lambda i: fly(
            ROOT / "models" / "rover.prism", a.steps, a.seed, work / f"rover{i}", twin=ROOT / "models" / "rover.toml"
        ),
    }
    runs: dict[str, list[dict]] = {name: [] for name in missions}
    for i in range(max(1, a.repeat)):  # interleaved: a change of the machine's load hits every mission alike
        for name, go in missions.items():
            runs[name].append(go(i))
    rows = {name: sorted(rs, key=lambda r: r["mission_s"])[len(rs) // 2] for name, rs in runs.items()}
    print(
        f"{'mission':34s} {'states':>8s} {'build s':>8s} {'steps':>5s} {'decision ms med/max':>20s} "
        f"{'storm ms med/max':>17s} {'mission s':>9s}"
    )
    for name, r in rows.items():
        d, b = r["decision_ms"], r["background_ms"]
        print(
            f"{name:34s} {r['states']:8,d} {r['build_s']:8.2f} {r['steps']:5d} {d[0]:9.1f}/{d[1]:<9.1f}  "
            f"{b[0]:8.1f}/{b[1]:<8.1f} {r['mission_s']:9.2f}"
        )
    print(f"\n{'median per step, ms':34s} {'observe':>8s} {'assess':>8s} {'solve':>8s}")
    for name, r in rows.items():
        p = r["parts_ms"]
        print(f"{name:34s} {p['observe']:8.2f} {p['assess']:8.2f} {p['solve']:8.2f}")


if __name__ == "__main__":
    main()
