"""Monitor loop: per-step time by stage, and the same steps with the model rebuilt each step,
side by side in one run.

    python benchmarks/monitor.py [--steps 12] [--default-only | --large-only]

A real mission is flown first (the paper's CVaR case on the default grid, and the same mission on a
20 x 20 grid); its logged states and posteriors are then replayed through two step functions,
interleaved step by step so that both see the same machine state:

* incremental (what ``twinguard monitor`` does): estimate -> instantiate the parametric model built
  once -> make the current state initial -> check + schedulers -> certificate -> decision;
* rebuild: render the scenario with the estimates substituted -> parse -> build a plain MDP ->
  current state initial -> the same check, certificate and decision.

Both must reach the same decision at every step (checked). Medians over the steps are printed.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from generator import load_scenario, parse_scenario, write_model  # noqa: E402
from verifier import storm  # noqa: E402
import stormpy  # noqa: E402

from verifier.storm import with_initial_state  # noqa: E402
from verifier.monitor import Mission, MissionModel, MonitorOptions, estimates_of, plan_at  # noqa: E402
from verifier.monitor.loop import DECIDE, rng_for  # noqa: E402
from verifier.core.risk import Beta  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from reverify import LARGE  # noqa: E402


def fly(mm, scenario, folder: Path, steps: int, seed: int) -> list[dict]:
    settings = MonitorOptions(seed=seed, steps=steps, true_q={"q_gen": 0.03, "q_agg": 0.10}).resolve(
        scenario, mm.parameters)
    log = folder / f"{scenario.name}.jsonl"
    Mission(mm, settings, log).run()
    records = [json.loads(x) for x in log.read_text().splitlines()]
    return [r for r in records if r["kind"] == "step" and r["plan"]], settings


def rebuild_step(scenario, mm, rec, settings, folder: Path) -> tuple[dict, str]:
    """The naive step: the estimates written into the PRISM file as constants, then parse + build."""
    t = {}
    t0 = time.perf_counter()
    est = estimates_of({k: Beta(v["alpha"], v["beta"]) for k, v in rec["posteriors"].items()}, settings)
    prism, _ = write_model(scenario, folder)
    t["render"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    # the naive path as stormpy offers it: parse, substitute the constants, build a float model
    prog = storm.define_constants(storm.parse_program(prism), {k: repr(v) for k, v in est.items()}, str(prism))
    model = stormpy.build_model(prog, options=stormpy.BuilderOptions(build_full=True))
    t["parse+build"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    sv, em = model.state_valuations, prog.expression_manager
    cols = [sv.get_values_states(em.get_variable(v)) for v in mm.variables]
    want = tuple(rec["state"][v] for v in mm.variables)
    s = next(i for i, row in enumerate(zip(*cols)) if tuple(int(x) for x in row) == want)
    mdp = with_initial_state(model, s)
    t["index"] = time.perf_counter() - t0
    a = mm.checker.analyse(mdp, settings["threshold"])
    t.update(a.timings)
    t0 = time.perf_counter()
    sched = a.scheduler if a.verdict == "holds" else a.safest
    choice = model.choice_labeling.get_labels_of_choice(
        int(model.transition_matrix.get_row_group_start(s)) + sched.get_choice(s).get_deterministic_choice())
    t["decide"] = time.perf_counter() - t0
    return t, sorted(choice)[0]


def incremental_step(mm, rec, settings) -> tuple[dict, str]:
    t = {}
    t0 = time.perf_counter()
    est = estimates_of({k: Beta(v["alpha"], v["beta"]) for k, v in rec["posteriors"].items()}, settings)
    t["estimate"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    s = mm.built.state_index(rec["state"])
    t["index"] = time.perf_counter() - t0
    plan = plan_at(mm, s, est, settings, rng_for(settings["seed"], rec["t"], DECIDE))
    t.update(plan.record["timings"])
    return t, mm.action_names[plan.choice]


def bench(scenario, steps: int, seed: int) -> dict:
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        t0 = time.perf_counter()
        mm = MissionModel(scenario, folder / "once")
        prep = time.perf_counter() - t0
        recs, settings = fly(mm, scenario, folder, steps, seed)
        inc, naive = [], []
        for rec in recs[:steps]:
            ti, ai = incremental_step(mm, rec, settings)
            tn, an = rebuild_step(scenario, mm, rec, settings, folder / "naive")
            if ai != an:
                raise SystemExit(f"t={rec['t']}: incremental decided {ai}, rebuild decided {an}")
            inc.append(ti)
            naive.append(tn)
    med = lambda rows, k: statistics.median(r.get(k, 0.0) for r in rows)
    total = lambda rows: statistics.median(sum(r.values()) for r in rows)
    return {"name": scenario.name, "states": mm.size["states"], "steps": len(inc), "prepare_once": prep,
            "incremental": {k: med(inc, k) for k in inc[0]}, "rebuild": {k: med(naive, k) for k in naive[0]},
            "incremental_total": total(inc), "rebuild_total": total(naive),
            "model_incremental": med(inc, "instantiate") + med(inc, "index"),
            "model_rebuild": med(naive, "render") + med(naive, "parse+build") + med(naive, "index")}


def show(r: dict) -> None:
    print(f"\n{r['name']}: {r['states']} states, {r['steps']} steps replayed from a flown mission "
          f"(one-off render + parametric build + indexing: {r['prepare_once']:.2f} s)")
    print(f"  {'stage':14s} {'incremental':>12s} {'rebuild':>12s}   (median seconds per step)")
    keys = list(dict.fromkeys(list(r["rebuild"]) + list(r["incremental"])))
    for k in keys:
        a, b = r["incremental"].get(k), r["rebuild"].get(k)
        fa = f"{a:12.4f}" if a is not None else f"{'-':>12s}"
        fb = f"{b:12.4f}" if b is not None else f"{'-':>12s}"
        print(f"  {k:14s} {fa} {fb}")
    print(f"  {'whole step':14s} {r['incremental_total']:12.4f} {r['rebuild_total']:12.4f}   "
          f"ratio {r['rebuild_total'] / r['incremental_total']:.1f}x")
    print(f"  {'model ready':14s} {r['model_incremental']:12.4f} {r['model_rebuild']:12.4f}   "
          f"ratio {r['model_rebuild'] / r['model_incremental']:.0f}x  (model for the step, before checking)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--seed", type=int, default=7)
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--default-only", action="store_true")
    g.add_argument("--large-only", action="store_true")
    a = ap.parse_args()
    print(f"stormpy {storm.versions().get('stormpy')}; each stage is the median over the replayed steps")
    if not a.large_only:
        show(bench(load_scenario(ROOT / "models" / "paper_cvar.toml"), a.steps, a.seed))
    if not a.default_only:
        show(bench(parse_scenario(LARGE.replace('name = "large_grid"', 'name = "large_grid"'), "large_grid.toml"),
                   a.steps, a.seed))


if __name__ == "__main__":
    main()
