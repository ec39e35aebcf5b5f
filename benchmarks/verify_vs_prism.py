"""One-shot verification, end to end: ``twinguard verify`` against PRISM (its explicit and its default
engine) on the same generated PRISM file, at the CVaR estimates of the scenario's priors.

    PRISM_BIN=/path/to/prism/bin/prism python benchmarks/verify_vs_prism.py [--scenario uav_delivery]
                                            [--repeats 3] [--engines explicit,default]

``twinguard generate SCENARIO -o DIR`` writes DIR/NAME.prism and .props; then, as subprocesses
(wall clock and the process's user + system CPU seconds, all its threads; medians of ``--repeats``
runs, the tools interleaved; process start-up included on both sides -- Python's imports for
twinguard, the JVM for PRISM):

* ``twinguard verify DIR/NAME.prism --param q=Q ... --no-html --out OUT`` -- Pmax and Rmin with
  sound bounds, both schedulers, their induced chains and the certificate, and the report;
* ``$PRISM_BIN DIR/NAME.prism DIR/two.props -const q=Q,... [-explicit]`` -- the two values
  (two.props: ``Pmax=? [ !"crash" U "goal" ]`` and ``R{"cost"}min=? [ F "done" ]``; PRISM's default
  value iteration, relative termination 1e-6), once per engine of ``--engines``: ``explicit``
  (``-explicit``) and ``default`` (PRISM's default, the hybrid engine on a symbolic build).

The two tools' Pmax and Rmin must agree to ~1e-6 (relative); the exit code is 1 if they do not.
Without PRISM_BIN (or --prism) the script says so and exits 0. The last line of stdout is JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twinguard.generator import load_scenario  # noqa: E402
from twinguard.verifier.core import risk  # noqa: E402

PROPERTIES = ('Pmax=? [ !"crash" U "goal" ]', 'R{"cost"}min=? [ F "done" ]')
TOLERANCE = 1e-6  # relative: both tools iterate to a relative precision of 1e-6


def twinguard_cmd() -> list[str]:
    """``python -m twinguard`` of the checkout this script lives in (see ``ENV``)."""
    return [sys.executable, "-m", "twinguard"]


# the checkout first on the path: the code timed is this script's own tree, whatever is installed
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT)] + [x for x in [os.environ.get("PYTHONPATH")] if x])}


def estimates(scenario) -> dict[str, float]:
    """The scenario's risk estimates (CVaR for uav_delivery) of its priors."""
    v = scenario.verify
    return {
        n: float(risk.estimate(risk.Beta(p.prior.alpha, p.prior.beta), v.estimator, alpha=v.alpha, epsilon=v.epsilon))
        for n, p in scenario.parameters.items()
    }


CPU: list[float] = []  # user + system CPU seconds of each command run by timed(), in order


def children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(cmd: list[str], ok_codes: tuple[int, ...] = (0,)) -> tuple[float, str]:
    """Wall seconds and stdout of one command; its CPU seconds (all threads) go to CPU."""
    t0, c0 = time.perf_counter(), children_cpu()
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV, cwd=ROOT)
    seconds = time.perf_counter() - t0
    CPU.append(children_cpu() - c0)
    if p.returncode not in ok_codes:
        raise SystemExit(f"{' '.join(cmd)} exited with {p.returncode}:\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}")
    return seconds, p.stdout


def run_twinguard(prism: Path, q: dict[str, float], out: Path) -> tuple[float, dict]:
    cmd = twinguard_cmd() + ["verify", str(prism)]
    for k, v in q.items():
        cmd += ["--param", f"{k}={v!r}"]
    cmd += ["--no-html", "--out", str(out)]
    # verify's exit code is the verdict: 0 holds, 1 violated, 3 inconclusive (all successful checks)
    seconds, _ = timed(cmd, ok_codes=(0, 1, 3))
    results = json.loads((out / "report.json").read_text())["results"]
    return seconds, {"pmax": results["max_safety"], "rmin": results["min_cost"], "cpu_s": CPU[-1]}


ENGINE_FLAGS = {"explicit": ["-explicit"], "default": []}


def run_prism(prism_bin: str, prism: Path, props: Path, q: dict[str, float], engine: str) -> tuple[float, dict]:
    cmd = [prism_bin, str(prism), str(props), "-const", ",".join(f"{k}={v!r}" for k, v in q.items())]
    cmd += ENGINE_FLAGS[engine]
    seconds, out = timed(cmd)
    found = re.findall(r"^Result:\s*(\S+)", out, flags=re.M)
    if len(found) != len(PROPERTIES):
        raise SystemExit(f"expected {len(PROPERTIES)} results from PRISM, got {found}:\n{out[-3000:]}")
    return seconds, {"pmax": float(found[0]), "rmin": float(found[1]), "cpu_s": CPU[-1]}


def agree(prism_value: float, tg: dict) -> tuple[bool, float]:
    """Within the tolerance of twinguard's value, or inside its sound bounds; the relative difference."""
    rel = abs(prism_value - tg["value"]) / max(abs(tg["value"]), 1e-300)
    return rel <= TOLERANCE or tg["lower"] <= prism_value <= tg["upper"], rel


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="uav_delivery")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--prism", default=os.environ.get("PRISM_BIN"), help="PRISM's bin/prism (default: $PRISM_BIN)")
    ap.add_argument("--engines", default="explicit,default", help="PRISM engines: explicit, default")
    a = ap.parse_args()
    engines = [e.strip() for e in a.engines.split(",") if e.strip()]
    if not engines or any(e not in ENGINE_FLAGS for e in engines):
        ap.error(f"--engines takes {', '.join(ENGINE_FLAGS)}")
    if not a.prism:
        print("PRISM_BIN is not set (nor --prism): nothing to compare against; skipped.")
        return 0
    if not (shutil.which(a.prism) or Path(a.prism).exists()):
        print(f"PRISM_BIN={a.prism} does not exist; skipped.")
        return 0
    q = estimates(load_scenario(ROOT / "models" / f"{a.scenario}.toml"))
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        timed(twinguard_cmd() + ["generate", a.scenario, "-o", str(folder / "gen")])
        prism = folder / "gen" / f"{a.scenario}.prism"
        props = folder / "two.props"
        props.write_text("".join(f"{x};\n" for x in PROPERTIES))
        tg, pr = [], {e: [] for e in engines}
        for i in range(a.repeats):  # interleaved: both tools see the same machine load
            tg.append(run_twinguard(prism, q, folder / f"out{i}"))
            for e in engines:
                pr[e].append(run_prism(a.prism, prism, props, q, e))
            print(
                f"run {i + 1}: twinguard {tg[-1][0]:.2f} s, "
                + ", ".join(f"PRISM {e} {pr[e][-1][0]:.2f} s" for e in engines),
                file=sys.stderr,
            )
    t_tg = statistics.median(t for t, _ in tg)
    t_pr = {e: statistics.median(t for t, _ in pr[e]) for e in engines}
    c_tg = statistics.median(r["cpu_s"] for _, r in tg)
    c_pr = {e: statistics.median(r["cpu_s"] for _, r in pr[e]) for e in engines}
    tv = tg[0][1]
    print(
        f"{a.scenario}: {', '.join(f'{k} = {v!r}' for k, v in q.items())} ({a.repeats} runs each, wall clock, "
        f"load average {os.getloadavg()[0]:.1f})"
    )
    print(
        f"  twinguard verify        {t_tg:7.2f} s wall, {c_tg:6.2f} s CPU   "
        f"(runs: {', '.join(f'{t:.2f}' for t, _ in tg)})"
    )
    for e in engines:
        print(
            f"  PRISM {e:17s} {t_pr[e]:7.2f} s wall, {c_pr[e]:6.2f} s CPU   "
            f"(runs: {', '.join(f'{t:.2f}' for t, _ in pr[e])}); twinguard/PRISM {t_tg / t_pr[e]:.2f}x wall, "
            f"{c_tg / c_pr[e]:.2f}x CPU"
        )
    ok = True
    for e in engines:
        pv = pr[e][0][1]
        for key, name in (("pmax", "Pmax"), ("rmin", "Rmin")):
            good, rel = agree(pv[key], tv[key])
            ok &= good
            print(
                f"  {name} ({e}): twinguard {tv[key]['value']!r} in [{tv[key]['lower']!r}, {tv[key]['upper']!r}], "
                f"PRISM {pv[key]!r}; relative difference {rel:.2e} {'ok' if good else 'DISAGREE'}"
            )
    print(
        json.dumps(
            {
                "scenario": a.scenario,
                "q": q,
                "repeats": a.repeats,
                "twinguard_s": t_tg,
                "prism_s": t_pr,
                "ratio": {e: t_tg / t_pr[e] for e in engines},
                "twinguard_cpu_s": c_tg,
                "prism_cpu_s": c_pr,
                "cpu_ratio": {e: c_tg / c_pr[e] for e in engines},
                "twinguard": tv,
                "prism": {e: pr[e][0][1] for e in engines},
                "agree": ok,
                "load": os.getloadavg()[0],
            }
        )
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
