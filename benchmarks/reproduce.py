"""The paper's reproduction (issue 15) in one command: the sweeps, their tables, the key figures.

    python benchmarks/reproduce.py                    # 100 missions per configuration, 2 workers, into repro/
    python benchmarks/reproduce.py --tables-only      # tables and figures again from an existing repro/
    python benchmarks/reproduce.py --bench-workers    # missions per minute with 1 and 2 workers

The sweeps are flown in priority order, each one ``python -m twinguard sweep ...`` in a subprocess
(its progress on stderr, its report.html and figures in its folder):

    a  paper_cvar over failure.cost = 500, 2000, 5000, 10000, 20000
    b  paper_map  over the same failure costs
    c  thresholds: paper_cvar verify.threshold = 0.85, 0.93; paper_map verify.threshold = 0.8, 0.87
       (the scenarios' own 0.9 / 0.85 are a / b at failure cost 10000)
    d  trials mode: monitor.trials = per_step for both (per_panel, the default, is a / b)

A sweep resumes: re-running with the same --out flies only the missions not finished yet, so the
command can be stopped and started again, or given more --runs later. The tables (markdown) go to
OUT/tables.md and reports/reproduction/tables.md, the figures to reports/reproduction/.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
import tomllib
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC_DIR = ROOT / "reports" / "reproduction"
COSTS = "500,2000,5000,10000,20000"
CASES = {"cvar": "models/paper_cvar.toml", "map": "models/paper_map.toml"}
PMAX = {"cvar": 0.948, "map": 0.878}  # Pmax at the prior estimates: thresholds must stay below

# (part, folder, case, --set argument), in the order they are flown
SWEEPS = [
    ("a", "sweep-cvar-cost", "cvar", f"failure.cost={COSTS}"),
    ("b", "sweep-map-cost", "map", f"failure.cost={COSTS}"),
    ("c", "sweep-cvar-threshold", "cvar", "verify.threshold=0.85,0.93"),
    ("c", "sweep-map-threshold", "map", "verify.threshold=0.8,0.87"),
    ("d", "sweep-cvar-trials", "cvar", "monitor.trials=per_step"),
    ("d", "sweep-map-trials", "map", "monitor.trials=per_step"),
]
TARGET, BAND = 22.0, 5.0  # the paper's reduction and the band called "agrees"


def now() -> str:
    return datetime.now(UTC).strftime("%H:%M:%S UTC")


def loadavg() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def say(msg: str) -> None:
    print(f"[{now()} load {loadavg()}] {msg}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------- flying
def check_thresholds() -> None:
    for _, _, case, setting in SWEEPS:
        key, _, vals = setting.partition("=")
        if key == "verify.threshold":
            for v in map(float, vals.split(",")):
                if v >= PMAX[case]:
                    sys.exit(f"threshold {v} of {case} is not below Pmax at the prior ({PMAX[case]})")


def fly(out: Path, runs_by_part: dict[str, int], workers: int, parts: str) -> int:
    check_thresholds()
    worst = 0
    for part, folder, case, setting in SWEEPS:
        runs = runs_by_part.get(part, 0)
        if part not in parts or runs <= 0:
            say(f"skip ({part}) {folder}")
            continue
        cmd = [
            sys.executable,
            "-m",
            "twinguard",
            "sweep",
            CASES[case],
            "--set",
            setting,
            "--runs",
            str(runs),
            "--workers",
            str(workers),
            "--out",
            str(out / folder),
        ]
        say(f"({part}) {folder}: {' '.join(cmd[1:])}")
        t0 = time.monotonic()
        code = subprocess.call(cmd, cwd=ROOT)
        say(f"({part}) {folder}: exit {code} after {time.monotonic() - t0:.0f} s")
        if code not in (0, 1, 5):  # 1 crash, 5 alert: the statistics are complete
            worst = max(worst, code)
    return worst


# ---------------------------------------------------------------------------------------------- tables
def fmt(x, digits=1) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


def ci(stat: dict, digits=1, scale=1.0) -> str:
    if not stat or stat.get("mean") is None:
        return "n/a"
    m = stat["mean"] * scale
    if not stat.get("ci95"):
        return fmt(m, digits)
    lo, hi = (v * scale for v in stat["ci95"])
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def rate(w: dict) -> str:
    if not w or not w.get("n"):
        return "n/a"
    lo, hi = w["ci95"]
    return f"{w['k']}/{w['n']} = {100 * w['rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


def threshold_of(sweep_dir: Path, entry: dict) -> float:
    with open(sweep_dir / entry["scenario"], "rb") as f:
        return float(tomllib.load(f)["verify"]["threshold"])


def verdict(crash: dict, p: float) -> str:
    """Where 1 - p lies against the crash rate's Wilson interval."""
    if not crash.get("ci95"):
        return "n/a"
    lo, hi = crash["ci95"]
    return "above" if lo > 1 - p else "below" if hi < 1 - p else "inside"


def rows(sweep_dir: Path) -> list[dict]:
    """One row per configuration of a sweep folder (sweep.json, else the campaigns' campaign.json)."""
    path = sweep_dir / "sweep.json"
    if not path.exists():
        return []
    doc = json.loads(path.read_text())
    out = []
    for e in doc["configurations"]:
        camp = sweep_dir / e["folder"] / "campaign.json"
        # campaign.json is written by every run of the campaign: newer than sweep.json if a run was cut short
        st = json.loads(camp.read_text()) if camp.exists() else e["statistics"]
        p = threshold_of(sweep_dir, e)
        med = st.get("median_cost_reduction_percent") or {}
        out.append(
            {
                "values": e["values"],
                "folder": e["folder"],
                "n": st["crash_rate"]["n"],
                "p": p,
                "stats": st,
                "median_total": med.get("total"),
                "median_manoeuvre": med.get("manoeuvre"),
                "crash_vs": verdict(st["crash_rate"], p),
            }
        )
    return out


def same_seeds(r: dict, n: int) -> dict:
    """A base row from the cost sweep on the first n seeds only, comparable with a shorter sweep."""
    if r["n"] <= n:
        return r
    from twinguard.verifier.monitor import MissionSettings
    from twinguard.verifier.monitor.series import statistics

    st = r["stats"]
    missions = [m for m in st["missions"] if m["seed"] < st["seeds"][0] + n]
    settings = MissionSettings.from_dict({**st["settings"], "seed": st["seeds"][0]}, file="campaign.json")
    new = statistics(st["scenario"], list(st["posterior_error"]), settings, st["seeds"][0], missions)
    med = new["median_cost_reduction_percent"]
    return {
        **r,
        "n": len(missions),
        "stats": new,
        "median_total": med["total"],
        "median_manoeuvre": med["manoeuvre"],
        "crash_vs": verdict(new["crash_rate"], r["p"]),
    }


def label(values: dict) -> str:
    return ", ".join(f"{k.split('.')[-1]} = {v}" for k, v in values.items())


HEAD = (
    "| configuration | n | E0 (prior) | failure x P(crash) in E0 | total reduction % | median | "
    "manoeuvre-only % | median | goal rate | crash rate | 1 - p | crash vs 1 - p | missions with an alert | "
    "abs. posterior error q_gen / q_agg |\n"
    "|---|---:|---:|---:|---:|---:|---:|---:|---|---|---:|---|---:|---|"
)


def row_md(r: dict, name: str | None = None) -> str:
    st = r["stats"]
    err = st.get("posterior_error", {})
    errs = " / ".join(fmt((err.get(k, {}).get("absolute") or {}).get("mean"), 4) for k in ("q_gen", "q_agg"))
    return (
        f"| {name or label(r['values'])} | {r['n']} | {fmt(st['initial_expected_cost'].get('mean'))} | "
        f"{fmt((st.get('expected_failure_cost') or {}).get('mean'))} | {ci(st['cost_reduction_percent'])} | "
        f"{fmt(r['median_total'])} | {ci(st['manoeuvre_cost_reduction_percent'])} | {fmt(r['median_manoeuvre'])} | "
        f"{rate(st['goal_rate'])} | {rate(st['crash_rate'])} | {1 - r['p']:.2f} | {r['crash_vs']} | "
        f"{st['runs_with_alerts']}/{r['n']} | {errs} |"
    )


def tables(out: Path) -> str:
    found = {folder: rows(out / folder) for _, folder, _, _ in SWEEPS}
    lines = [
        "# Reproduction tables",
        "",
        f"From `{out}` ({now()}, {datetime.now(UTC):%Y-%m-%d}); means with 95 % t-intervals, "
        "rates with 95 % Wilson intervals; `crash vs 1 - p`: whether 1 - p lies inside, above or below "
        "the crash rate's interval (`below`: fewer crashes than the threshold allows).",
        "",
    ]
    titles = {
        "sweep-cvar-cost": "(a) CVaR case (`paper_cvar`, threshold 0.9), over the failure cost",
        "sweep-map-cost": "(b) MAP case (`paper_map`, threshold 0.85), over the failure cost",
        "sweep-cvar-threshold": "(c) CVaR case, threshold (failure cost 10000)",
        "sweep-map-threshold": "(c) MAP case, threshold (failure cost 10000)",
        "sweep-cvar-trials": "(d) CVaR case, trials mode (failure cost 10000)",
        "sweep-map-trials": "(d) MAP case, trials mode (failure cost 10000)",
    }
    base = {
        "cvar": next((r for r in found["sweep-cvar-cost"] if r["values"].get("failure.cost") == 10000), None),
        "map": next((r for r in found["sweep-map-cost"] if r["values"].get("failure.cost") == 10000), None),
    }
    for _, folder, case, _ in SWEEPS:
        rs = found[folder]
        lines += [f"## {titles[folder]}", ""]
        if not rs:
            lines += [f"Not flown (no `{folder}/sweep.json`).", ""]
            continue
        lines.append(HEAD)
        extra = []
        if base[case] is not None and "threshold" in folder:
            extra = [(base[case], f"threshold = {base[case]['p']} (from the cost sweep)")]
        if base[case] is not None and "trials" in folder:
            extra = [(base[case], "trials = per_panel (from the cost sweep)")]
        n = max(r["n"] for r in rs)
        extra = [(same_seeds(r, n), f"{name}, seeds 0-{n - 1}" if r["n"] > n else name) for r, name in extra]
        ordered = [(r, None) for r in rs] + extra
        if "threshold" in folder:
            ordered.sort(key=lambda x: x[0]["p"])
        lines += [row_md(r, name) for r, name in ordered] + [""]
    lines += [f"## Median reduction within {TARGET:.0f} +/- {BAND:.0f} %", ""]
    for metric, key in (("total", "median_total"), ("manoeuvre-only", "median_manoeuvre")):
        hits = [
            f"{folder.replace('sweep-', '').split('-')[0]} {label(r['values'])} ({r[key]:.1f} %)"
            for folder, rs in found.items()
            for r in rs
            if r[key] is not None and abs(r[key] - TARGET) <= BAND
        ]
        lines.append(f"- {metric}: " + ("; ".join(hits) if hits else "none"))
    lines.append("")
    return "\n".join(lines) + "\n"


def campaign_figures(folder: Path) -> None:
    """A campaign of a sweep has no figures of its own: ``twinguard report`` draws them from its JSON."""
    fig = folder / "figures" / "campaign-convergence.svg"
    camp = folder / "campaign.json"
    if camp.exists() and (not fig.exists() or fig.stat().st_mtime < camp.stat().st_mtime):
        subprocess.call(
            [sys.executable, "-m", "twinguard", "report", str(folder), "--no-md"], cwd=ROOT, stdout=subprocess.DEVNULL
        )


def copy_figures(out: Path, doc_dir: Path) -> list[str]:
    """Per sweep its crash rate against 1 - p; the posterior convergence of the failure-cost-10000
    campaigns (the scenarios' own settings) and of the trials-mode campaigns."""
    doc_dir.mkdir(parents=True, exist_ok=True)
    copied = []
    for part, folder, _, _ in SWEEPS:
        d = out / folder
        if not d.is_dir():
            continue
        picks = sorted((d / "figures").glob("*crash_rate*.svg"))
        for e in rows(d):
            if part == "d" or (part in "ab" and e["values"].get("failure.cost") == 10000):
                campaign_figures(d / e["folder"])
                picks += sorted((d / e["folder"] / "figures").glob("campaign-convergence.svg"))
        for src in picks:
            rel = src.relative_to(d).as_posix()
            name = f"{folder}--" + rel.replace("/figures/", "--").replace("figures/", "").replace("/", "--")
            shutil.copyfile(src, doc_dir / name)
            copied.append(name)
    return copied


def write_tables(out: Path, doc_dir: Path) -> None:
    if not out.is_dir():
        sys.exit(f"{out}: no such output folder (fly it first)")
    text = tables(out)
    figs = copy_figures(out, doc_dir)
    text += "## Figures (in this folder)\n\n" + "".join(f"- `{f}`\n" for f in figs)
    (out / "tables.md").write_text(text)
    (doc_dir / "tables.md").write_text(text)
    print(text)
    say(f"tables: {out / 'tables.md'}, {doc_dir / 'tables.md'}; {len(figs)} figures in {doc_dir}")


# ---------------------------------------------------------------------------------------------- benchmark
def bench_workers(out: Path, runs: int, counts: list[int]) -> None:
    """The same campaign (paper_cvar, seeds 0..runs-1) into a fresh folder per worker count."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S")
    results = []
    for w in counts:
        folder = out / f"bench-{stamp}" / f"workers-{w}"
        folder.parent.mkdir(parents=True, exist_ok=True)
        before = loadavg()
        cmd = [
            sys.executable,
            "-m",
            "twinguard",
            "campaign",
            CASES["cvar"],
            "--runs",
            str(runs),
            "--workers",
            str(w),
            "--no-html",
            "--quiet",
            "--out",
            str(folder),
        ]
        say(f"bench: {' '.join(cmd[1:])}")
        t0 = time.monotonic()
        code = subprocess.call(cmd, cwd=ROOT)
        outer = time.monotonic() - t0
        timing = json.loads((folder / "timings.json").read_text())
        wall = timing["last_run"]["wall_seconds"]
        missions = timing["missions"].values()
        per = sum(m["seconds"] for m in missions) / max(1, len(missions))
        results.append((w, runs, wall, outer, per, before, loadavg(), code))
    print(
        "\n| workers | missions | wall (timings.json) | missions per minute | speed-up | "
        "mean seconds per mission on a worker | load average before / after |"
    )
    print("|---:|---:|---:|---:|---:|---:|---|")
    base = results[0][2]
    for w, n, wall, outer, per, before, after, code in results:
        print(
            f"| {w} | {n} | {wall:.1f} s | {60 * n / wall:.2f} | {base / wall:.2f}x | {per:.1f} s | "
            f"{before} / {after} |"
        )
    print(
        f"\nmachine: {os.cpu_count()} cores; command: python benchmarks/reproduce.py --bench-workers "
        f"--bench-runs {runs} --out {out}"
    )


# ---------------------------------------------------------------------------------------------- main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=100, help="missions per configuration (default 100)")
    ap.add_argument(
        "--runs-extra",
        type=int,
        default=None,
        help="missions per configuration of the threshold (c) and trials (d) sweeps "
        "(default: --runs); fewer when time is short",
    )
    ap.add_argument("--workers", type=int, default=2, help="worker processes of the local Dask cluster (default 2)")
    ap.add_argument("--out", type=Path, default=ROOT / "repro", help="output folder (default repro/)")
    ap.add_argument(
        "--doc-dir",
        type=Path,
        default=DOC_DIR,
        help="where the tables and figures are copied (default reports/reproduction/)",
    )
    ap.add_argument("--parts", default="abcd", help="which sweeps to fly, in priority order (default abcd)")
    ap.add_argument("--tables-only", action="store_true", help="only the tables and figures, from an existing --out")
    ap.add_argument(
        "--bench-workers",
        action="store_true",
        help="instead: fly paper_cvar with 1 and 2 workers into fresh folders, print missions per minute",
    )
    ap.add_argument("--bench-runs", type=int, default=8, help="missions of the workers benchmark (default 8)")
    ap.add_argument("--bench-counts", default="1,2", help="worker counts of the benchmark (default 1,2)")
    a = ap.parse_args(argv)
    out = a.out if a.out.is_absolute() else Path.cwd() / a.out
    if a.bench_workers:
        bench_workers(out, a.bench_runs, [int(x) for x in a.bench_counts.split(",")])
        return 0
    code = 0
    if not a.tables_only:
        extra = a.runs if a.runs_extra is None else a.runs_extra
        code = fly(out, {"a": a.runs, "b": a.runs, "c": extra, "d": extra}, a.workers, a.parts)
    write_tables(out, a.doc_dir)
    return code


if __name__ == "__main__":
    sys.exit(main())
