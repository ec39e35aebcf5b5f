"""The monitor loop through four planning paths, on the same seeded mission, in one process.

    python benchmarks/monitor.py [--sizes paper,1e5,1e6] [--steps 40 | --steps paper=40,1e5=8,1e6=8]
                                 [--naive-steps 5 | --naive-steps paper=5,1e5=3,1e6=1] [--seed 7]
                                 [--robust-steps 10 | --robust-steps paper=10,1e5=3,1e6=2]
                                 [--max-states 2000000]

Paths (twinguard.verifier.monitor.plan):

* naive    -- per step: render the scenario, build a plain MDP from the text at the estimates
              (``storm.build(prism, values=...)``), make the current state initial, run the full check
              (``Checker(program).analyse``) and decide. Replayed only on the first ``--naive-steps``
              planned steps (state, estimates) of the baseline mission's log; its ``mission_s`` is an
              estimate: the median step times the baseline mission's number of planned steps.
* baseline -- ``planner="storm"`` (the storm planner): instantiate the parametric model built once,
              full re-verification with Storm (Pmax, min cost, both schedulers, certificate).
* lean     -- ``planner="engine", fast_path=False``: one Storm call per step, the rest in numpy.
* engine   -- ``planner="engine"`` (fast path on, default gap): a step flies the previous solution
              when its certificate holds; the Storm call runs after the decision (``background``),
              and the next estimate's (the one a manoeuvre without damage leads to) starts on a
              helper process at the decision, beside this one's: two solves in flight on two cores.

* robust   -- ``estimator="robust"`` (the credible box of the posteriors at every step: the robust
              value iteration for the plans, each plan's worst case on its own chain certified
              inductively, twinguard.verifier.planning.robust), on the first ``--robust-steps`` steps
              of the same seed (default 10 at paper scale, 3 and 2 on the grids); another estimator,
              so it flies its own steps (``same_steps`` and the other comparisons are null). Its
              ``vs_engine`` is its median step over the engine's: the price of a robust step;
              ``certificates`` counts the steps by the proof that stood (inductive or lifting).
              The plans' robust value iteration sweeps the states ahead of the current state only;
              ``robust_whole``: the same with it over the whole model (the route before).

The three real missions are ``Mission(...).run()`` with the same seed and true q; the simulation
draws step t's outcome from (seed, t), so they fly the same steps whenever they decide alike
(checked: ``same_steps`` counts the planned steps whose state and estimates equal the baseline's at
the same t). A step's time is
observe + update + estimate + decision (the wall time from the observation to the decision);
``mission_s`` is the whole ``run()`` (log writes included). The model is built and the engine's
affine model and the simulated asset prepared once per scenario, before any timing (``build_s``,
``prepare_s``). ``spmv_ms`` is one ``A @ x`` with the instantiated matrix (scipy CSR) at the prior
estimates: the unit of a numpy evaluation sweep on this machine.

Scenarios: ``paper`` (models/paper_cvar.toml) and the same mission scaled to a 17 x 17 grid
(~1.1e5 states) and a 53 x 53 grid (~1.0e6 states): targets and no-fly walls scaled from the paper's.
A k = side/10 times longer flight wears the wings k times more, so the grids also get k times
sturdier wings (priors' beta and true q scaled: Be(2, 66) -> Be(2, 66k), q 3 % -> 3 %/k) and a
k times dearer failure; the threshold stays p = 0.9. (With the paper's damage unscaled the 17 x 17
grid's best achievable safety at the prior is 0.805 < p: the measured steps flew the safest policy
with an alert, the engine's fast path never applied, and at 53 x 53 the min-cost policy's safety is
<= 0.011. With the scaling the 17 x 17 min-cost policy's safety at the prior is 0.973, the paper's 0.947.)

Each path reports the median, p90, p95 and max of its step times and its ratios to the storm
planner (``vs_storm``: baseline's median / the path's median, likewise p90 and mission time), the
mission's CPU seconds (``mission_cpu_s``: this process's and the engine's helper processes', where
Storm and numpy run, so other load on the machine inflates wall time but much less CPU time; the
helpers' share is ``helpers``) and the 1-minute load average at its end.
The last line of stdout is the JSON of every measurement; progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twinguard.generator import parse_scenario, write_model  # noqa: E402
from twinguard.verifier import storm  # noqa: E402
from twinguard.verifier.core.risk import Beta  # noqa: E402
from twinguard.verifier.monitor import (  # noqa: E402
    Mission,
    MissionModel,
    MissionSettings,
    MonitorOptions,
    estimates_of,
    priors_of,
)
from twinguard.verifier.monitor.plan import robust_planner  # noqa: E402
from twinguard.verifier.planning import Checker  # noqa: E402
from twinguard.verifier.planning.engine import REUSE_ORDER, WARM_SAFEST  # noqa: E402

PAPER = ROOT / "models" / "paper_cvar.toml"
GRIDS = {"paper": 10, "1e5": 17, "1e6": 53}  # grid side per size (measured: 35,784 / ~1.07e5 / ~1.0e6)
DEFAULT_STEPS = {"paper": 40}  # the big sizes: 8 (a Storm call takes seconds there)
BIG_STEPS = 8
NAIVE_STEPS = {"paper": 5, "1e5": 3, "1e6": 1}  # a naive step at 1e6 re-parses and rebuilds ~1e6 states
ROBUST_STEPS = {"paper": 10, "1e5": 3, "1e6": 2}  # robust_whole's value iteration runs over the whole model
MISSIONS = {
    "baseline": {"planner": "storm"},
    "lean": {"planner": "engine", "fast_path": False},
    "engine_before": {"planner": "engine"},
    "engine": {"planner": "engine"},
    "engine_cold_safest": {"planner": "engine"},
}
# the engine's certified solves per path (Engine.set_warm: reuse_order, safest): before issue 26's
# item 1 (every chain ordered afresh, the first safest solve from Storm), the default (the first
# safest solve from the min-cost policy), and the default before that (the first safest from Storm)
WARM = {"engine_before": (False, False), "engine_cold_safest": (True, False)}
ROBUST = {
    "robust": {"planner": "engine", "estimator": "robust"},
    "robust_whole": {"planner": "engine", "estimator": "robust"},
}
# the robust planner per path (RobustPlanner.on_chain, nature's corners warm-started, on_ahead): the
# default (plans by the value iteration on the states ahead, evaluated and certified on their
# chains), and the same with the value iteration over the whole model (the route before)
ROBUST_ROUTE = {"robust": (True, False, True), "robust_whole": (True, False, False)}
# the paper's no-fly walls as segments of the 10 x 10 grid, scaled with the grid
WALLS = [((4, 1), (4, 5)), ((4, 5), (6, 5)), ((7, 7), (7, 9)), ((1, 6), (3, 6)), ((8, 6), (8, 6))]
TARGETS = [(8, 2), (1, 9), (9, 9)]


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# -- scenarios ----------------------------------------------------------------------------------


def scaled_scenario(size: str):
    """paper_cvar's text with the grid (and its targets and walls) scaled to GRIDS[size]."""
    text, n = PAPER.read_text(), GRIDS[size]
    if n == 10:
        return parse_scenario(text, str(PAPER))
    k = n / 10
    cells = []
    for (x0, y0), (x1, y1) in WALLS:
        X0, Y0, X1, Y1 = (round(v * k) for v in (x0, y0, x1, y1))
        cells += [
            [x, y]
            for x in range(min(X0, X1), max(X0, X1) + 1)
            for y in range(min(Y0, Y1), max(Y0, Y1) + 1)
            if [x, y] not in cells
        ]
    targets = [[min(n - 1, round(x * k)), min(n - 1, round(y * k))] for x, y in TARGETS]
    text = re.sub(r"(?m)^width = 10", f"width = {n}", text)
    text = re.sub(r"(?m)^height = 10", f"height = {n}", text)
    text = re.sub(r"(?m)^targets = \[.*?\]\]", f"targets = {targets}", text)
    text = re.sub(r"(?m)^no_fly = \[.*?\]\]", f"no_fly = {cells}", text)
    text = text.replace('name = "paper_cvar"', f'name = "grid{n}"')
    # a k times longer flight with k times sturdier wings and a k times dearer failure: the damage
    # per mission, and the failure's weight against the manoeuvres' cost, stay the paper's
    text = re.sub(r"beta = (\d+) \}", lambda m: f"beta = {round(int(m.group(1)) * k)} }}", text)
    text = re.sub(r"(?m)^true = ([0-9.]+)", lambda m: f"true = {float(m.group(1)) / k:.6g}", text)
    text = re.sub(r"(?m)^cost = 10000", f"cost = {round(10000 * k)}", text)
    return parse_scenario(text, f"grid{n}.toml")


def prepare(scenario, folder: Path, max_states: int) -> tuple[MissionModel, dict]:
    """The mission model (built once) with its engine and simulated asset ready; their times."""
    log(f"[{scenario.name}] building (estimated <= {scenario.estimated_states:,} states) ...")
    t0 = time.perf_counter()
    mm = MissionModel(scenario, folder / "model", max_states=max_states)
    build_s = time.perf_counter() - t0
    log(f"[{scenario.name}] {mm.size['states']:,} states, built in {build_s:.1f} s; preparing the engine ...")
    t0 = time.perf_counter()
    _ = mm.engine  # the affine model (probes of the instantiator)
    mm.truth(scenario.true_values())  # the simulated asset (else the first mission pays it)
    return mm, {"build_s": build_s, "prepare_s": time.perf_counter() - t0}


# -- the three real missions --------------------------------------------------------------------


def fly(
    mm: MissionModel, name: str, folder: Path, seed: int, steps: int
) -> tuple[list[dict], float, float, dict, dict]:
    """One real mission on path ``name``: its planned step records, wall and CPU seconds (this
    process and the engine's helper processes), settings, and the helpers' share (their CPU
    seconds, and the solves whose Storm values they computed)."""
    opts = MonitorOptions(seed=seed, steps=steps, true_q=mm.scenario.true_values(), **{**MISSIONS, **ROBUST}[name])
    settings = opts.resolve(mm.scenario, mm.parameters)
    path = folder / f"{mm.scenario.name}-{name}.jsonl"
    every = 1 if mm.size["states"] > 50_000 else 10

    def progress(rec: dict) -> None:
        if rec.get("plan") and rec["t"] % every == 0:
            log(
                f"[{mm.scenario.name}] {name:8s} t={rec['t']:3d} {rec['plan']['route']:9s} "
                f"step {step_ms(rec):9.1f} ms  background {rec['timings'].get('background', 0.0) * 1e3:9.1f} ms"
            )

    eng = mm.engine
    eng.set_warm(*WARM.get(name, (REUSE_ORDER, WARM_SAFEST)))
    if name in ROBUST_ROUTE:
        planner = robust_planner(mm)
        planner.on_chain, warm, planner.on_ahead = ROBUST_ROUTE[name]
        planner.set_warm(warm)
    t0, c0, h0, n0 = time.perf_counter(), time.process_time(), eng.helper_cpu_seconds(), eng.helped
    Mission(mm, settings, path, progress=progress).run()
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    helpers = {"cpu_s": eng.helper_cpu_seconds() - h0, "solves": eng.helped - n0}
    records = [json.loads(x) for x in path.read_text().splitlines()]
    return [r for r in records if r["kind"] == "step" and r["plan"]], seconds, cpu, settings, helpers


def ahead_share(mm: MissionModel, records: list[dict]) -> dict:
    """The states ahead of each step's state as a share of the model's states that are not done
    (the states a robust step's value iteration sweeps on the default path): median, min, max."""
    am = mm.engine.am
    wanted = {tuple(sorted(r["state"].items())) for r in records}
    index: dict[tuple, int] = {}
    for s in range(am.n_states):  # the steps' states by their valuations
        key = tuple(sorted(mm.valuation(s).items()))
        if key in wanted:
            index[key] = s
            if len(index) == len(wanted):
                break
    live = int((~am.done).sum())
    shares = []
    for r in records:
        ahead = mm.engine.ahead(index[tuple(sorted(r["state"].items()))])
        if ahead is not None:
            shares.append(int(ahead.sum()) / live)
    return {"median": statistics.median(shares), "min": min(shares), "max": max(shares)} if shares else {}


def step_ms(rec: dict) -> float:
    """Observation to decision: observe + update + estimate + decision (t = 0 has no observation)."""
    t = rec["timings"]
    return 1e3 * sum(t.get(k, 0.0) for k in ("observe", "update", "estimate", "decision"))


def spread(values: list[float]) -> dict:
    return {
        "median": statistics.median(values),
        "p90": float(np.percentile(values, 90)),
        "p95": float(np.percentile(values, 95)),
        "max": max(values),
    }


def same_steps(records: list[dict], baseline: list[dict]) -> tuple[int, int | None]:
    """The planned steps at which this mission stood where the baseline stood, with its estimates,
    and the first t at which it did not (None: never)."""
    at = {r["t"]: (r["state"], r["estimates"]) for r in baseline}
    same = [at.get(r["t"]) == (r["state"], r["estimates"]) for r in records]
    return sum(same), next((r["t"] for r, ok in zip(records, same) if not ok), None)


def agreeing_steps(mm: MissionModel, records: list[dict], baseline: list[dict]) -> tuple[int, list[dict]]:
    """The planned steps that agree with the baseline's, ties counted: a step agrees when it stands
    where the baseline stood at the same t with its estimates, or when the last step at which both
    stood together decided differently and both decisions are certified optimal there within the
    tie tolerance (Engine.tied: the same policy kind, each choice's value bounds within POLICY_TIE
    of the optimum's) -- then the missions part on a tie, and the steps until they meet again
    agree. The ties found (t, the two actions, certified or not)."""
    base = {r["t"]: r for r in baseline}
    agree, ties, explained = 0, [], False
    for r in records:
        b = base.get(r["t"])
        if b is None:
            continue
        if (r["state"], r["estimates"]) != (b["state"], b["estimates"]):
            agree += explained
            continue
        agree += 1
        mine, theirs = r["decision"], b["decision"]
        explained = False
        if mine["action"] == theirs["action"]:
            continue
        kind = {"min_cost": "cost", "max_safety": "safety"}.get(mine["policy"])
        ok = False
        if kind is not None and mine["policy"] == theirs["policy"]:
            s = mm.built.state_index(r["state"])
            q = {k: float(v) for k, v in r["estimates"].items()}
            actions = mm.choices(s)
            ok = mm.engine.tied(q, s, [actions[mine["action"]], actions[theirs["action"]]], kind)
        ties.append({"t": r["t"], "actions": [mine["action"], theirs["action"]], "certified_tie": ok})
        explained = ok
    return agree, ties


def counts(records: list[dict], key) -> dict[str, int]:
    out: dict[str, int] = {}
    for r in records:
        out[str(key(r))] = out.get(str(key(r)), 0) + 1
    return out


def vs_storm(paths: dict) -> None:
    """Each path's ratios to the storm planner (baseline): > 1 means faster than it."""
    b = paths["baseline"]
    for x in paths.values():
        x["vs_storm"] = {
            "step_median": b["step_ms"]["median"] / x["step_ms"]["median"],
            "step_p90": b["step_ms"]["p90"] / x["step_ms"]["p90"],
            "mission": b["mission_s"] / x["mission_s"],
            "mission_cpu": b["mission_cpu_s"] / x["mission_cpu_s"],
        }


def mission_path(records: list[dict], seconds: float, cpu: float) -> dict:
    return {
        "step_ms": spread([step_ms(r) for r in records]),
        "background_ms": spread([1e3 * r["timings"].get("background", 0.0) for r in records]),
        "mission_s": seconds,
        "mission_cpu_s": cpu,
        "steps": len(records),
        "load": os.getloadavg()[0],
        "routes": counts(records, lambda r: r["plan"]["route"]),
        "policies": counts(records, lambda r: r["decision"]["policy"]),
        "alerts": counts(records, lambda r: (r.get("alert") or {}).get("kind", "none")),
        "verdicts": counts(records, lambda r: r["plan"]["verdict"]),
        # the three slowest steps: what the tail of the decision waits for
        "tail": [
            {"t": r["t"], "route": r["plan"]["route"], "policy": r["decision"]["policy"], "step_ms": step_ms(r)}
            for r in sorted(records, key=step_ms)[-3:]
        ],
        "stages_ms": {
            k: 1e3 * statistics.median(r["timings"].get(k, 0.0) for r in records)
            for k in dict.fromkeys(k for r in records for k in r["timings"])
        },
    }


# -- the naive path -----------------------------------------------------------------------------


def naive_step(scenario, mm: MissionModel, rec: dict, settings: MissionSettings, folder: Path) -> tuple[float, str]:
    """Render, build a plain MDP at the estimates from the text, current state initial, full check,
    decide: the Storm path done from text. Its wall seconds and the action decided."""
    t0 = time.perf_counter()
    est = estimates_of({k: Beta(d["alpha"], d["beta"]) for k, d in rec["posteriors"].items()}, settings)
    prism, _ = write_model(scenario, folder, force=True)
    built = storm.build(prism, values=est)
    s = built.state_index(rec["state"])
    mdp = storm.with_initial_state(built.model, s)
    # mm.stopping: the graph property the monitor computes once (True on these missions)
    a = Checker(built.program).analyse(mdp, settings.threshold, stopping=mm.stopping)
    sched = a.scheduler if a.verdict == "holds" else a.safest
    row = int(mdp.transition_matrix.get_row_group_start(s)) + storm.scheduler_choice(sched, s)
    action = sorted(mdp.choice_labeling.get_labels_of_choice(row))[0]
    return time.perf_counter() - t0, action


def naive_path(
    scenario, mm: MissionModel, baseline: list[dict], settings: MissionSettings, folder: Path, n: int
) -> dict:
    """The naive step replayed on the baseline mission's first n planned steps."""
    times, agree, c0 = [], 0, time.process_time()
    for rec in baseline[:n]:
        seconds, action = naive_step(scenario, mm, rec, settings, folder / "naive")
        times.append(seconds * 1e3)
        agree += action == rec["decision"]["action"]
        log(
            f"[{scenario.name}] naive    t={rec['t']:3d} step {seconds * 1e3:9.1f} ms  "
            f"{action} (baseline: {rec['decision']['action']})"
        )
    return {
        "step_ms": spread(times),
        "background_ms": spread([0.0] * len(times)),
        "same_steps": len(times),
        # estimated: median step x the baseline mission's planned steps (only n steps replayed)
        "mission_s": statistics.median(times) / 1e3 * len(baseline),
        "steps": len(baseline),
        "mission_cpu_s": (time.process_time() - c0) / len(times) * len(baseline),
        "load": os.getloadavg()[0],
        "replayed": len(times),
        "decisions_agree": agree,
        "mission_s_estimated": True,
    }


# -- one scenario -------------------------------------------------------------------------------


def spmv_ms(mm: MissionModel, q: dict, budget: float = 1.0) -> float:
    """The median time of one A @ x with the instantiated matrix at q (scipy CSR)."""
    A = mm.engine.am.matrix(q)
    x = np.random.default_rng(0).random(A.shape[1])
    A @ x
    times, t_end = [], time.perf_counter() + budget
    while len(times) < 5 or (time.perf_counter() < t_end and len(times) < 500):
        t0 = time.perf_counter()
        A @ x
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def bench(size: str, steps: int, naive_steps: int, seed: int, max_states: int, robust_steps: int = 0) -> dict:
    scenario = scaled_scenario(size)
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        mm, prep = prepare(scenario, folder, max(max_states, 5_000_000) if size == "1e6" else max_states)
        paths, flown = {}, {}
        for name in MISSIONS:
            records, seconds, cpu, settings, helpers = fly(mm, name, folder, seed, steps)
            flown[name] = (records, settings)
            paths[name] = mission_path(records, seconds, cpu + helpers["cpu_s"])
            paths[name]["helpers"] = helpers
            paths[name]["same_states"], paths[name]["diverged_at"] = same_steps(records, flown["baseline"][0])
            paths[name]["same_steps"], paths[name]["ties"] = agreeing_steps(mm, records, flown["baseline"][0])
            log(
                f"[{scenario.name}] {name}: {len(records)} planned steps in {seconds:.1f} s "
                f"({paths[name]['same_steps']} at the baseline's state and estimates)"
            )
        for name in ROBUST if robust_steps > 0 else ():
            records, seconds, cpu, _, helpers = fly(mm, name, folder, seed, robust_steps)
            paths[name] = mission_path(records, seconds, cpu + helpers["cpu_s"])
            paths[name]["helpers"] = helpers
            for k in ("same_steps", "diverged_at", "same_states", "ties"):  # another estimator
                paths[name][k] = None
            paths[name]["certificates"] = counts(records, lambda r: r["plan"]["robust"].get("certificate", "lifting"))
            paths[name]["ahead_share"] = ahead_share(mm, records)
            log(f"[{scenario.name}] {name}: {len(records)} planned steps in {seconds:.1f} s")
        records, settings = flown["baseline"]
        naive = naive_path(scenario, mm, records, settings, folder, naive_steps)
        paths = {"naive": naive, **paths}
        vs_storm(paths)
        for name in ROBUST if robust_steps > 0 else ():
            r, e = paths[name], paths["engine"]
            r["vs_engine"] = {
                "step_median": r["step_ms"]["median"] / e["step_ms"]["median"],
                "step_cpu_per_step": (r["mission_cpu_s"] / r["steps"]) / (e["mission_cpu_s"] / e["steps"]),
            }
        prior = estimates_of(priors_of(scenario, mm.parameters), settings)
        engine = flown["engine"][0]
        unit = spmv_ms(mm, prior)
        for x in paths.values():  # the step in sparse mat-vecs of this machine
            x["step_spmv"] = {k: x["step_ms"][k] / unit for k in ("median", "p90", "p95")}
        return {
            "name": scenario.name,
            "threshold": settings.threshold,
            "priors": {k: [p.prior.alpha, p.prior.beta] for k, p in scenario.parameters.items()},
            "true_q": scenario.true_values(),
            "states": mm.size["states"],
            "transitions": mm.size["transitions"],
            "choices": mm.size.get("choices"),
            "spmv_ms": unit,
            **prep,
            "fast_path_share": sum(r["plan"]["route"] == "pipelined" for r in engine) / len(engine),
            "paths": paths,
        }


# -- output -------------------------------------------------------------------------------------


def machine() -> dict:
    cpu = next(
        (
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("model name")
        ),
        "?",
    )
    return {"nproc": os.cpu_count(), "cpu": cpu, "stormpy": storm.versions().get("stormpy")}


def show(r: dict) -> None:
    p = r["paths"]
    print(
        f"\n{r['name']} (p = {r['threshold']:g}, priors {r['priors']}, true q {r['true_q']}): {r['states']:,} states, "
        f"{r['transitions']:,} transitions; build {r['build_s']:.1f} s, "
        f"prepare (affine model + simulated asset) {r['prepare_s']:.2f} s; one A @ x {r['spmv_ms']:.3f} ms"
    )
    print(
        f"  {'path':9s} {'steps':>5s} | {'step ms: median':>15s} {'p90':>9s} {'max':>9s} | "
        f"{'background ms: median':>21s} {'p90':>9s} | {'mission s':>9s} | "
        f"{'vs storm: median':>16s} {'p90':>6s} {'mission':>7s} {'cpu':>6s} | {'load':>4s}"
    )
    for name, x in p.items():
        st, bg, r_ = x["step_ms"], x["background_ms"], x["vs_storm"]
        mark = "*" if x.get("mission_s_estimated") else " "
        print(
            f"  {name:9s} {x['steps']:5d} | {st['median']:15.1f} {st['p90']:9.1f} {st['max']:9.1f} | "
            f"{bg['median']:21.1f} {bg['p90']:9.1f} | {x['mission_s']:8.1f}{mark} | "
            f"{r_['step_median']:15.2f}x {r_['step_p90']:5.2f}x {r_['mission']:6.2f}x "
            f"{r_['mission_cpu']:5.2f}x | {x['load']:4.1f}"
        )
    n = p["naive"]
    print(
        f"  * naive: {n['replayed']} steps replayed from the baseline's log ({n['decisions_agree']} of them "
        f"decided as the baseline did); mission s = median step x the baseline's {n['steps']} steps"
    )
    e, b, lean = p["engine"], p["baseline"], p["lean"]
    print(
        f"  same steps as the baseline (state and estimates at each t): lean {lean['same_steps']}, "
        f"engine {e['same_steps']} of {b['steps']} (first different t: lean {lean['diverged_at']}, "
        f"engine {e['diverged_at']})"
    )
    for name in ("baseline", "lean", "engine_before", "engine", "engine_cold_safest"):
        x = p[name]
        print(
            f"  {name}: routes {x['routes']}, policies flown {x['policies']}, verdicts {x['verdicts']}, "
            f"alerts {x['alerts']}"
        )
        if name != "baseline":
            sv = x["step_spmv"]
            print(
                f"    {name} step in A @ x: median {sv['median']:.0f}, p90 {sv['p90']:.0f}, p95 {sv['p95']:.0f}; "
                f"same steps {x['same_steps']} (ties counted; same states {x['same_states']}, ties {x['ties']}); "
                f"slowest: {x['tail']}"
            )
    print(
        f"  engine: fast path on {100 * r['fast_path_share']:.0f} % of the planned steps; its helper processes "
        f"computed Storm's values for {e['helpers']['solves']} of {e['steps']} solves ahead of time, in "
        f"{e['helpers']['cpu_s']:.1f} CPU s (counted in its mission CPU)"
    )
    print(
        f"  ratios: naive/engine per step {n['step_ms']['median'] / e['step_ms']['median']:.0f}x; "
        f"baseline/engine whole mission {b['mission_s'] / e['mission_s']:.1f}x; "
        f"baseline/lean per step {b['step_ms']['median'] / lean['step_ms']['median']:.1f}x; "
        f"engine median step = {e['step_ms']['median'] / r['spmv_ms']:.0f} A @ x"
    )
    robust = [name for name in ROBUST if name in p]
    for name in robust:
        rb = p[name]
        print(
            f"  {name}: {rb['steps']} steps, median step {rb['step_ms']['median']:.1f} ms = "
            f"{rb['vs_engine']['step_median']:.1f}x the engine's; CPU per step "
            f"{rb['vs_engine']['step_cpu_per_step']:.1f}x the engine's; policies flown {rb['policies']}, "
            f"alerts {rb['alerts']}, certificates {rb['certificates']}, states ahead {rb['ahead_share']}"
        )
    for name in ("baseline", "lean", "engine", *robust):
        stages = ", ".join(f"{k} {v:.1f}" for k, v in p[name]["stages_ms"].items() if v >= 0.05)
        print(f"  {name} stages (median ms): {stages}")


def parse_counts(text: str | None, sizes: list[str], defaults: dict[str, int]) -> dict[str, int]:
    """N (every size) or SIZE=N,...; the others from ``defaults``."""
    out = {s: defaults[s] for s in sizes}
    if text is None:
        return out
    if "=" not in text:
        return {s: int(text) for s in sizes}
    for part in text.split(","):
        k, v = part.split("=")
        out[k.strip()] = int(v)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="paper,1e5,1e6", help="comma-separated: paper, 1e5, 1e6")
    ap.add_argument("--steps", default=None, help="N, or SIZE=N,... (default: paper=40, 1e5=8, 1e6=8)")
    ap.add_argument("--naive-steps", default=None, help="N, or SIZE=N,... (default: paper=5, 1e5=3, 1e6=1)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--robust-steps", default=None, help="N, or SIZE=N,... (default: paper=10, 1e5=3, 1e6=2)")
    ap.add_argument("--max-states", type=int, default=2_000_000)
    a = ap.parse_args()
    sizes = [s.strip() for s in a.sizes.split(",") if s.strip()]
    unknown = [s for s in sizes if s not in GRIDS]
    if unknown:
        ap.error(f"unknown size(s) {', '.join(unknown)}; use {', '.join(GRIDS)}")
    steps = parse_counts(a.steps, sizes, {s: DEFAULT_STEPS.get(s, BIG_STEPS) for s in GRIDS})
    naive = parse_counts(a.naive_steps, sizes, NAIVE_STEPS)
    robust = parse_counts(a.robust_steps, sizes, ROBUST_STEPS)
    m = machine()
    print(
        f"machine: {m['nproc']} CPUs ({m['cpu']}); stormpy {m['stormpy']}; seed {a.seed}; "
        f"steps {steps}; naive steps {naive}; robust steps {robust}; times are wall clock",
        flush=True,
    )
    rows = []
    for s in sizes:
        rows.append(bench(s, steps[s], naive[s], a.seed, a.max_states, robust[s]))
        show(rows[-1])
        sys.stdout.flush()
    print(json.dumps({"machine": m, "seed": a.seed, "scenarios": rows}))


if __name__ == "__main__":
    main()
