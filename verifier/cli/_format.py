"""The text the commands print: a model description (inspect), the verify summary, the mission
summary and the campaign table."""

from __future__ import annotations


def format_description(d: dict) -> str:
    lines = [f"{d['file']}: {d['type'].upper()}"]
    lines.append("constants:")
    if not d["constants"]:
        lines.append("  (none)")
    for c in d["constants"]:
        state = f"= {c['value']}" if c["defined"] else "undefined"
        lines.append(f"  {c['name']} : {c['type']} {state}")
    lines.append(f"parameters: {', '.join(d['parameters']) if d['parameters'] else '(none)'}")
    for m in d["modules"]:
        lines.append(f"module {m['name']} ({m['commands']} commands):")
        for v in m["variables"]:
            rng = f"[{v['range'][0]}..{v['range'][1]}]" if v["range"] else "bool"
            lines.append(f"  {v['name']} : {rng} init {v['init']}")
    lines.append("labels:")
    for lab in d["labels"]:
        lines.append(f"  \"{lab['name']}\" = {lab['expression']}")
    lines.append(f"reward structures: {', '.join(d['reward_structures']) if d['reward_structures'] else '(none)'}")
    if d.get("size"):
        s = d["size"]
        kind = "parametric MDP" if s["parametric"] else "MDP"
        lines.append(f"built {kind}: {s['states']} states, {s['transitions']} transitions, {s['choices']} choices "
                     f"({s['build_seconds']:.2f} s)")
    return "\n".join(lines)


def verify_summary(report: dict, paths) -> str:
    lines = [report["verdict_line"]]
    m = report["model"]
    lines.append(f"model: {m['source']} ({m['states']} states, {m['transitions']} transitions, "
                 f"{m['choices']} choices)")
    for name, e in report["estimates"].items():
        lines.append(f"  {name} = {e['value']:.6f} ({e['estimator']})")
    res = report["results"]
    if res:
        for key, label in (("max_safety", "max safety"), ("min_cost", "min expected cost"),
                           ("scheduler_safety", "min-cost scheduler safety"),
                           ("scheduler_cost", "min-cost scheduler cost")):
            b = res[key]
            lines.append(f"  {label:27s} {b['value']:.6f}  [{b['lower']:.6f}, {b['upper']:.6f}]")
        c = report.get("constrained")
        if c and c["optimal"]:
            lines.append(f"  constrained optimum         {c['optimal']['cost']:.6f}  (safety {c['optimal']['safety']:.6f}, "
                         f"{c['optimal']['scheduler']['kind']}; Storm multi() {c['multi_value']})")
            d = c["deterministic"]
            lines.append(f"  best deterministic vertex   {d['cost']:.6f}  (safety {d['safety']:.6f}, gap {d['gap']:.6g})")
        cert = report["certificate"]
        lines.append(f"  certificate: {'ok' if cert['ok'] else 'DISAGREEMENT'} ({len(cert['checks'])} checks)")
    for p in report["properties"]:
        v = f" -> {p['verdict']}" if p["verdict"] else ""
        lines.append(f"  {p['property']}: {p['value']:.10g}  [{p['lower']:.10g}, {p['upper']:.10g}]{v}")
    lines.append("report: " + " , ".join(str(p) for p in paths))
    return "\n".join(lines)


def _fmt_beta(p: dict) -> str:
    return f"Be({p['alpha']:g}, {p['beta']:g})"


def mission_summary(summary: dict, settings: dict, log_path) -> str:
    s = summary
    head = {"goal": "GOAL REACHED", "crash": "CRASH", "steps_exhausted": "NOT FINISHED (step limit)"}.get(
        s["outcome"], s["outcome"].upper())
    src = f"seed {settings['seed']}" if settings["source"] == "simulation" else f"stream {settings['observations']}"
    lines = [f"mission: {head} after {s['steps']} steps ({src}; {settings['estimator']}, {settings['mode']} mode, "
             f"threshold {settings['threshold']:g})"]
    e0, c, r = s["initial_expected_cost"], s["actual_cost"], s["cost_reduction_percent"]
    lines.append(f"  initial expected cost (t = 0, prior)  {e0:.3f}" if e0 is not None else
                 "  initial expected cost: none (the mission started in goal or crash)")
    lines.append(f"  actual total cost                     {c:.3f}")
    if r is not None:
        lines.append(f"  cost reduction                        {r:.2f} %")
    sp = s.get("initial_cost_split")
    if sp:
        lines.append(f"    of which expected failure cost      {sp['expected_failure_cost']:.3f} (failure cost x P(crash))")
        if sp["manoeuvre_cost_reduction_percent"] is not None:
            lines.append(f"    manoeuvre cost: expected {sp['expected_manoeuvre_cost']:.3f}, actual "
                         f"{sp['actual_manoeuvre_cost']:.3f}, reduction {sp['manoeuvre_cost_reduction_percent']:.2f} %")
    lines.append(f"  alerts                                {s['alerts']}")
    for k, p in s["posteriors"].items():
        true = f", true {p['true']:.4f}" if "true" in p else ""
        lines.append(f"  {k}: {_fmt_beta(p)}, mean {p['mean']:.4f}, estimate {p['estimate']:.4f}{true}")
    lines.append(f"log: {log_path}")
    return "\n".join(lines)


def campaign_table(c: dict, path) -> str:
    def ci(d, fmt="{:.2f}"):
        if d["mean"] is None:
            return "n/a"
        if d["ci95"] is None:
            return fmt.format(d["mean"])
        return f"{fmt.format(d['mean'])}  [{fmt.format(d['ci95'][0])}, {fmt.format(d['ci95'][1])}]"

    def rate(d):
        return f"{100 * d['rate']:.1f} %  [{100 * d['ci95'][0]:.1f}, {100 * d['ci95'][1]:.1f}]"

    st = c["settings"]
    lines = [f"campaign {c['scenario']}: {c['runs']} missions, seeds {c['seeds'][0]}..{c['seeds'][1]} "
             f"({st['estimator']}, {st['mode']} mode, threshold {st['threshold']:g})",
             "  quantity                          mean  [95 % CI]",
             f"  initial expected cost (prior)     {ci(c['initial_expected_cost'])}",
             f"  actual total cost                 {ci(c['actual_cost'])}",
             f"  cost reduction (%)                {ci(c['cost_reduction_percent'])}",
             f"  expected failure cost at t = 0    {ci(c['expected_failure_cost'])}",
             f"  manoeuvre-cost reduction (%)      {ci(c['manoeuvre_cost_reduction_percent'])}",
             f"  steps flown                       {ci(c['steps'], '{:.1f}')}",
             f"  goal rate                         {rate(c['goal_rate'])}",
             f"  crash rate                        {rate(c['crash_rate'])}",
             f"  missions with an alert            {c['runs_with_alerts']}"]
    for p, e in c["posterior_error"].items():
        lines.append(f"  {p} posterior mean - true        {ci(e['signed'], '{:+.4f}')}  (|error| {ci(e['absolute'], '{:.4f}')})")
    lines.append(f"campaign: {path}")
    return "\n".join(lines)
