"""The text the commands print: a model description (inspect), the verify summary, the mission
summary and the campaign table."""

from __future__ import annotations


def number(x, digits: int = 10) -> str:
    """A float as a person writes it: at most ``digits`` significant digits, no binary noise
    (0.16999999999999998 -> 0.17, 1451.7242139 -> 1451.724214 with digits=10)."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if v != v or v in (float("inf"), float("-inf")):
        return str(v)
    return f"{v:.{digits}g}"


def state_text(valuation: dict) -> str:
    """A state as the options take it: ``x=1,y=0,z1=2``."""
    return ",".join(f"{k}={v}" for k, v in valuation.items())


def constant_text(value: str | None) -> str:
    """A constant's value from Storm: an exact rational ``17/100`` (or ``(1 / 3)``) shown as a decimal
    when it has a short one, else as the fraction with its decimal."""
    from fractions import Fraction

    if value is None:
        return ""
    text = str(value).strip()
    inner = text[1:-1].strip() if text.startswith("(") and text.endswith(")") else text
    try:
        f = Fraction(inner.replace(" ", ""))
    except (ValueError, ZeroDivisionError):
        return text
    if f.denominator == 1:
        return str(f.numerator)
    d = f.denominator
    while d % 2 == 0:
        d //= 2
    while d % 5 == 0:
        d //= 5
    exact = d == 1 and len(str(f.denominator)) <= 12
    shown = number(float(f), 12)
    return shown if exact else f"{f.numerator}/{f.denominator} (~{number(float(f), 6)})"


def format_description(d: dict) -> str:
    head = f"{d['file']}: {d['type'].upper()}"
    if d.get("scenario"):
        head += f" (rendered from the scenario {d['scenario']})"
    lines = [head, "constants:"]
    if not d["constants"]:
        lines.append("  (none)")
    for c in d["constants"]:
        state = f"= {constant_text(c['value'])}" if c["defined"] else "undefined"
        if c.get("default"):
            state += " (the file's default: PRISM and Storm need it set)"
        lines.append(f"  {c['name']} : {c['type']} {state}")
    lines.append(f"parameters: {', '.join(d['parameters']) if d['parameters'] else '(none)'}")

    def variable_lines(variables: list[dict]) -> None:
        for v in variables:
            rng = f"[{v['range'][0]}..{v['range'][1]}]" if v["range"] else "bool"
            lines.append(f"  {v['name']} : {rng}" + (f" init {v['init']}" if v["init"] is not None else ""))

    if d.get("globals"):
        lines.append("global variables:")
        variable_lines(d["globals"])
    for m in d["modules"]:
        lines.append(f"module {m['name']} ({m['commands']} commands):")
        variable_lines(m["variables"])
    if d.get("initial_states"):
        lines.append(f"initial states (init ... endinit): {d['initial_states']}")
    lines.append("labels:")
    for lab in d["labels"]:
        lines.append(f"  \"{lab['name']}\" = {lab['expression']}")
    lines.append(f"reward structures: {', '.join(d['reward_structures']) if d['reward_structures'] else '(none)'}")
    if d.get("size"):
        s = d["size"]
        kind = "parametric MDP" if s["parametric"] else "MDP"
        lines.append(
            f"built {kind}: {s['states']:,} states, {s['transitions']:,} transitions, {s['choices']:,} choices "
            f"({s['build_seconds']:.2f} s)"
        )
    return "\n".join(lines)


def verify_summary(report: dict, paths) -> str:
    lines = [report["verdict_line"]]
    m = report["model"]
    lines.append(f"model: {m['source']} ({m['states']} states, {m['transitions']} transitions, {m['choices']} choices)")
    if report.get("from_state"):
        lines.append(f"  from state {state_text(report['from_state'])}")
    for name, e in report["estimates"].items():
        lines.append(f"  {name} = {number(e['value'], 6)} ({e['estimator']})")
    res = report["results"]
    if res:
        for key, label in (
            ("max_safety", "max safety"),
            ("min_cost", "min expected cost"),
            ("scheduler_safety", "min-cost scheduler safety"),
            ("scheduler_cost", "min-cost scheduler cost"),
        ):
            b = res[key]
            lines.append(f"  {label:27s} {b['value']:.6f}  [{b['lower']:.6f}, {b['upper']:.6f}]")
        c = report.get("constrained")
        if c and c["optimal"]:
            lines.append(
                f"  constrained optimum         {c['optimal']['cost']:.6f}  (safety {c['optimal']['safety']:.6f}, "
                f"{c['optimal']['scheduler']['kind']}; Storm multi() {number(c['multi_value'])})"
            )
            d = c["deterministic"]
            lines.append(
                f"  best deterministic vertex   {d['cost']:.6f}  (safety {d['safety']:.6f}, gap {d['gap']:.6g})"
            )
        cert = report["certificate"]
        lines.append(f"  certificate: {'ok' if cert['ok'] else 'DISAGREEMENT'} ({len(cert['checks'])} checks)")
    if report.get("hint"):
        lines.append(f"  hint: {report['hint']}")
    settings = report.get("settings")
    if settings:
        lines.append(f"  settings from {settings['file']}: {', '.join(settings['taken'])}")
    if report.get("properties_line"):
        lines.append(report["properties_line"])
    for p in report["properties"]:
        v = f" -> {p['verdict']}" if p["verdict"] else ""
        several = p.get("initial_states")
        if several:  # decided over all initial states; each one's value below
            lo, hi = p["range"]
            shown = f"{lo:.10g} to {hi:.10g} over {len(several)} initial states"
        else:
            shown = f"{p['value']:.10g}"
        lines.append(f"  {p['property']}: {shown}  [{p['lower']:.10g}, {p['upper']:.10g}]{v}")
        lines.append(f"      checked as {p['checked']}: {p['meaning']}")
        for s in several or ():
            at = ", ".join(f"{k}={x}" for k, x in s["state"].items())
            w = f" -> {s['verdict']}" if s["verdict"] else ""
            lines.append(f"      initial state ({at}): {s['value']:.10g}  [{s['lower']:.10g}, {s['upper']:.10g}]{w}")
    lines.append("report: " + " , ".join(str(p) for p in paths))
    return "\n".join(lines)


def _fmt_beta(p: dict) -> str:
    return f"Be({p['alpha']:g}, {p['beta']:g})"


def mission_summary(summary: dict, settings, log_path) -> str:
    """The summary lines of a mission (``settings``: its MissionSettings)."""
    s = summary
    head = {"goal": "GOAL REACHED", "crash": "CRASH", "steps_exhausted": "NOT FINISHED (step limit)"}.get(
        s["outcome"], s["outcome"].upper()
    )
    src = f"seed {settings.seed}" if settings.simulated else f"stream {settings.observations}"
    lines = [
        f"mission: {head} after {s['steps']} steps ({src}; {settings.estimator}, {settings.mode} mode, "
        f"threshold {settings.threshold:g})"
    ]
    e0, c, r = s["initial_expected_cost"], s["actual_cost"], s["cost_reduction_percent"]
    lines.append(
        f"  initial expected cost (t = 0, prior)  {e0:.3f}"
        if e0 is not None
        else "  initial expected cost: none (the mission started in goal or crash)"
    )
    lines.append(f"  actual total cost                     {c:.3f}")
    if r is not None:
        lines.append(f"  cost reduction                        {r:.2f} %")
    sp = s.get("initial_cost_split")
    if sp:
        lines.append(
            f"    of which expected failure cost      {sp['expected_failure_cost']:.3f} (failure cost x P(crash))"
        )
        if sp["manoeuvre_cost_reduction_percent"] is not None:
            lines.append(
                f"    manoeuvre cost: expected {sp['expected_manoeuvre_cost']:.3f}, actual "
                f"{sp['actual_manoeuvre_cost']:.3f}, reduction {sp['manoeuvre_cost_reduction_percent']:.2f} %"
            )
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
        if d["rate"] is None:  # no mission flown (every one failed)
            return "n/a"
        return f"{100 * d['rate']:.1f} %  [{100 * d['ci95'][0]:.1f}, {100 * d['ci95'][1]:.1f}]"

    st = c["settings"]
    rows = [
        ("initial expected cost (prior)", ci(c["initial_expected_cost"])),
        ("actual total cost", ci(c["actual_cost"])),
        ("cost reduction (%)", ci(c["cost_reduction_percent"])),
        ("expected failure cost at t = 0", ci(c["expected_failure_cost"])),
        ("manoeuvre-cost reduction (%)", ci(c["manoeuvre_cost_reduction_percent"])),
        ("steps flown", ci(c["steps"], "{:.1f}")),
        ("goal rate", rate(c["goal_rate"])),
        ("crash rate", rate(c["crash_rate"])),
        ("missions with an alert", str(c["runs_with_alerts"])),
    ]
    for p, e in c["posterior_error"].items():  # one a parameter: per band, q_gen_b0 ...
        rows.append(
            (f"{p} posterior mean - true", f"{ci(e['signed'], '{:+.4f}')}  (|error| {ci(e['absolute'], '{:.4f}')})")
        )
    width = max(34, *(len(name) + 2 for name, _ in rows))  # one column of values (as ever, or after the longest name)
    lines = [
        f"campaign {c['scenario']}: {c['runs']} missions, seeds {c['seeds'][0]}..{c['seeds'][1]} "
        f"({st['estimator']}, {st['mode']} mode, threshold {st['threshold']:g})",
        f"  {'quantity'.ljust(width)}mean  [95 % CI]",
        *(f"  {name.ljust(width)}{value}" for name, value in rows),
    ]
    lines.append(f"campaign: {path}")
    return "\n".join(lines)
