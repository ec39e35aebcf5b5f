"""verify, end to end: scenario (or PRISM file) -> model built once -> estimates -> instantiate ->
check -> scheduler -> certificate -> report."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import stormpy

from generator import Scenario, write_model
from generator.errors import UsageError

from . import __version__, analysis, risk, scheduler, storm
from .model import BuiltModel, build, with_initial_state
from .report import SCHEMA, now, safety_clause
from .storm import Bounds

EXIT_CODES = {"holds": 0, "computed": 0, "violated": 1, "inconclusive": 3, "error": 4}


@dataclass
class VerifyOptions:
    estimator: str | None = None          # None: the scenario's
    alpha: float | None = None
    epsilon: float | None = None
    threshold: float | None = None
    fixed: dict[str, float] = field(default_factory=dict)   # parameter -> value (overrides estimator)
    precision: float = 1e-6
    spec: analysis.Spec = field(default_factory=analysis.Spec)
    properties: tuple[str, ...] = ()
    constants: dict[str, str] = field(default_factory=dict)
    spec_given: bool = False        # the user named labels/reward explicitly: they must exist
    progress: object = None         # callable(str) told of each stage (the CLI prints it on stderr)

    def say(self, stage: str) -> None:
        if callable(self.progress):
            self.progress(stage)
    mode: str = "penalty"           # penalty: min expected cost; constrained: min cost s.t. safety >= p
    posteriors: dict = field(default_factory=dict)   # parameter -> risk.Beta replacing the prior
    state: dict | None = None       # verify from this state (variable -> value) instead of the initial one


def estimates_for(scenario: Scenario | None, parameters: list[str], opts: VerifyOptions) -> dict[str, dict]:
    """The value of every parameter: a risk measure of its prior, or a fixed value."""
    out = {}
    settings = scenario.verify if scenario else None
    estimator = opts.estimator or (settings.estimator if settings else "fixed")
    alpha = opts.alpha if opts.alpha is not None else (settings.alpha if settings else 0.25)
    epsilon = opts.epsilon if opts.epsilon is not None else (settings.epsilon if settings else 0.01)
    unknown = sorted((set(opts.fixed) | set(opts.posteriors)) - set(parameters))
    if unknown:
        raise UsageError(f"{', '.join(unknown)} is not a parameter of this model",
                         hint=f"parameters: {', '.join(parameters) or 'none'}")
    for name in parameters:
        prior = None
        if scenario and name in scenario.parameters:
            p = scenario.parameters[name].prior
            prior = risk.Beta(p.alpha, p.beta)
        posterior = opts.posteriors.get(name, prior)
        if name in opts.fixed:
            value, how, level = opts.fixed[name], "fixed", None
        elif estimator == "fixed":
            raise UsageError(f"estimator 'fixed' needs a value for {name}",
                             hint=f"give --{name.replace('_', '-')} Q or --param {name}=Q")
        elif posterior is None:
            raise UsageError(f"parameter {name} has no prior to estimate it from",
                             hint=f"give its value with --param {name}=Q")
        else:
            value = risk.estimate(posterior, estimator, alpha=alpha, epsilon=epsilon)
            how = estimator
            level = alpha if estimator in ("cvar", "var") else (epsilon if estimator == "worst" else None)
        out[name] = {"value": float(value), "estimator": how, "alpha": alpha, "epsilon": epsilon, "level": level,
                     "prior": prior.as_dict() if prior else None,
                     "posterior": posterior.as_dict() if posterior else None}
    return out


_COMPARISONS = {"GEQ": ">=", "GREATER": ">", "LEQ": "<=", "LESS": "<"}


@dataclass
class UserProperty:
    """A property from --property: the quantitative formula to check and, if it had one, its bound."""

    text: str
    formula: object
    comparison: str | None
    bound: float | None

    @property
    def checked(self) -> str:
        return str(self.formula)


def prepare_property(text: str, prop) -> UserProperty:
    """``P>=0.9 [..]`` becomes ``Pmin=? [..]`` with bound (>=, 0.9): on an MDP a bound without
    min/max must hold for every scheduler. Qualitative and multi-objective formulas are refused."""
    f = prop.get_raw_formula()
    if not (f.is_probability_operator_formula or f.is_reward_operator_formula):
        raise UsageError(f"--property {text!r} is not a P or R operator",
                         hint="write e.g. 'Pmax=? [F \"goal\"]' or 'P>=0.9 [F \"goal\"]'")
    q = f.clone()
    comparison = bound = None
    if f.has_bound:
        comparison = _COMPARISONS[str(f.comparison_type).split(".")[-1]]
        bound = float(f.threshold_expr.evaluate_as_double())
        q.remove_bound()
        if not f.has_optimality_type:
            OD = stormpy.logic.OptimizationDirection
            q.set_optimality_type(OD.MINIMIZE if comparison in (">=", ">") else OD.MAXIMIZE)
    return UserProperty(text=text, formula=q, comparison=comparison, bound=bound)


def _bound_verdict(b: Bounds, cmp: str, bound: float) -> str:
    sat = {">=": lambda v: v >= bound, ">": lambda v: v > bound, "<=": lambda v: v <= bound, "<": lambda v: v < bound}[cmp]
    lo, hi = sat(b.lower), sat(b.upper)
    return "holds" if lo and hi else ("violated" if not lo and not hi else "inconclusive")


def check_properties(built: BuiltModel, mdp, texts: tuple[str, ...], precision: float) -> list[dict]:
    env = storm.sound_environment(precision)
    out = []
    for text in texts:
        up = prepare_property(text, built.properties.get(text) or storm.parse_property(text, built.program))
        r = storm.run(stormpy.model_checking, mdp, up.formula, environment=env, what=f"checking {text}")
        if not r.is_quantitative():
            raise UsageError(f"--property {text!r} has no numerical value")
        b = Bounds.of(r[mdp.initial_states[0]])
        out.append({"property": text, "checked": up.checked, **b.as_dict(), "comparison": up.comparison,
                    "bound": up.bound, "verdict": _bound_verdict(b, up.comparison, up.bound) if up.comparison else None})
    return out


def overall_verdict(safety_verdict: str | None, properties: list[dict], certificate_ok: bool) -> str:
    if not certificate_ok:
        return "error"
    verdicts = [v for v in [safety_verdict] + [p["verdict"] for p in properties] if v]
    if not verdicts:
        return "computed"
    for v in ("violated", "inconclusive"):
        if v in verdicts:
            return v
    return "holds"


def verify_built(built: BuiltModel, out_dir: Path, opts: VerifyOptions, *, scenario: Scenario | None = None,
                 source: str, render_seconds: float = 0.0) -> dict:
    """Everything after the build: estimates, instantiation, checks, certificate, scheduler export."""
    t_total = time.perf_counter()
    threshold = opts.threshold if opts.threshold is not None else (scenario.verify.threshold if scenario else 0.99)
    if not 0.0 <= threshold <= 1.0:
        raise UsageError(f"--threshold must be a probability in [0, 1], got {threshold}")
    estimates = estimates_for(scenario, list(built.parameters), opts)
    t0 = time.perf_counter()
    opts.say("instantiating the model")
    valuation = {k: v["value"] for k, v in estimates.items()}
    mdp = built.instantiate(valuation)
    from_state = None
    if opts.state:
        if not built.same_structure(valuation):
            raise UsageError("verifying from a given state needs every parameter strictly inside (0, 1)",
                             hint="a value of 0 or 1 removes transitions and renumbers the states")
        index = built.state_index(opts.state, what="--from-state")
        with_initial_state(mdp, index)
        from_state = built.valuation_of(index)
    t_inst = time.perf_counter() - t0
    has_safety = all(built.program.has_label(lab) for lab in (opts.spec.goal, opts.spec.crash)) and \
        built.program.has_reward_model(opts.spec.reward)
    spec = opts.spec
    if spec.done and not built.program.has_label(spec.done):
        spec = analysis.Spec(goal=spec.goal, crash=spec.crash, reward=spec.reward, done=None)
    if opts.spec_given and not has_safety:
        analysis.Checker(built.program, spec, opts.precision)   # raises, naming the missing label
    if scenario is None and not has_safety and not opts.properties:
        raise UsageError(f"{source} has no \"{opts.spec.goal}\"/\"{opts.spec.crash}\" labels and reward "
                         f"\"{opts.spec.reward}\" to check safety and cost with",
                         hint="name them with --goal-label/--crash-label/--reward, or give --property")
    result = None
    constrained = None
    sched_info = None
    policy_map = None
    if opts.mode not in ("penalty", "constrained"):
        raise UsageError(f"unknown mode {opts.mode!r}", hint="use penalty or constrained")
    timings = {"render": render_seconds, "build": built.build_seconds, "instantiate": t_inst}
    if has_safety or scenario is not None:
        checker = analysis.Checker(built.program, spec, opts.precision)
        opts.say("checking safety and cost, certifying the schedulers")
        result = checker.analyse(mdp, threshold)
        timings.update(result.timings)
        path = out_dir / ("scheduler_min_cost.json" if opts.mode == "constrained" else "scheduler.json")
        summary = scheduler.export(result.induced, built.program, built.variables, path, objective="min_cost")
        sched_info = {"path": str(path), "objective": "min_cost", "summary": summary}
        if scenario is not None:
            policy_map = scheduler.export_policy_map(mdp, result.scheduler, built, out_dir / "policy_map.json",
                                                     objective="min_cost")
        if opts.mode == "constrained":
            opts.say("constrained planning: Pareto search, multi(), LP, certificates")
            constrained = _constrained(built, mdp, spec, opts, result, threshold, out_dir, timings)
            sched_info = constrained.pop("_scheduler")
    t0 = time.perf_counter()
    properties = check_properties(built, mdp, opts.properties, opts.precision)
    if opts.properties:
        timings["properties"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_total + built.build_seconds + render_seconds
    safety_verdict = result.verdict if result else None
    cert_ok = result.certificate.ok if result else True
    if constrained is not None:
        safety_verdict = constrained["verdict"]
        cert_ok = cert_ok and constrained["certificate"]["ok"]
    verdict = overall_verdict(safety_verdict, properties, cert_ok)
    if verdict == "error":
        line = "Verdict: ERROR -- the certificate found a disagreement between Storm and the re-check (see report)"
    else:
        parts = []
        if constrained is not None:
            parts.append(constrained["clause"])
        elif result is not None:
            parts.append(safety_clause(result.verdict, result.scheduler_safety.as_dict(), threshold))
            if not result.feasible:
                parts[-1] += f"; no scheduler can meet it (max safety {result.max_safety.upper:.6f})"
        failing = [p for p in properties if p["verdict"] in ("violated", "inconclusive")]
        parts += [f"{p['property']} {p['verdict']}" for p in failing]
        line = f"Verdict: {verdict.upper()}" + (" -- " + "; ".join(parts) if parts else "")
    report = {
        "schema": SCHEMA,
        "created": now(),
        "model": {"name": scenario.name if scenario else Path(source).stem, "source": source,
                  "scenario": scenario.path if scenario else None, "prism": built.source,
                  **built.size, "parameters": list(built.parameters),
                  "shortest_mission": scenario.spec.get("shortest_mission") if scenario else None},
        "estimates": estimates,
        "from_state": from_state,
        "threshold": threshold,
        "mode": opts.mode,
        "results": result.results() if result else None,
        "constrained": constrained,
        "properties": properties,
        "verdict": verdict,
        "verdict_line": line,
        "certificate": _certificate(result, constrained),
        "scheduler": sched_info,
        "policy_map": Path(policy_map["path"]).name if policy_map else None,
        "scenario": scheduler.scenario_context(scenario) if scenario else None,
        "timings": timings,
        "versions": {"twinguard": __version__, **storm.versions()},
        "precision": opts.precision,
    }
    return report


def verify_scenario(scenario: Scenario, out_dir: Path, opts: VerifyOptions) -> dict:
    t0 = time.perf_counter()
    prism, _ = write_model(scenario, out_dir)
    t_render = time.perf_counter() - t0
    opts.say(f"building the parametric model of {scenario.name}")
    built = build(prism, properties=opts.properties, stochastic_by_construction=True)
    return verify_built(built, out_dir, opts, scenario=scenario, source=scenario.path, render_seconds=t_render)


def verify_prism(path: Path, out_dir: Path, opts: VerifyOptions) -> dict:
    opts.say(f"building {path}")
    built = build(path, opts.constants, opts.properties)
    return verify_built(built, out_dir, opts, source=str(path))


def _certificate(result, constrained) -> dict | None:
    if result is None:
        return None
    cert = result.certificate.as_dict()
    if constrained is not None:
        checks = cert["checks"] + constrained["certificate"]["checks"]
        cert = {"ok": all(c["ok"] for c in checks), "checks": checks}
    return cert


def _constrained(built, mdp, spec, opts, result, threshold, out_dir, timings) -> dict:
    """Minimum expected cost subject to P[!crash U goal] >= threshold, with certified schedulers."""
    from .constrained import Solver

    t0 = time.perf_counter()
    solver = Solver(mdp, built.program, spec, opts.precision)
    res = solver.solve(threshold, pmax=result.max_safety, penalty_scheduler=result.scheduler,
                       safest_scheduler=result.safest)
    timings["constrained"] = time.perf_counter() - t0
    timings.update({f"constrained_{k}": v for k, v in res.timings.items()})

    def describe(name, pol, objective):
        if pol is None:
            return None
        info = solver.export(pol, built.variables, out_dir / f"scheduler_{objective}.json", objective)
        return {**pol.point(), "storm": res.checked.get(name), "deterministic": pol.deterministic,
                "source": pol.source, "scheduler": info}

    out = {
        "threshold": threshold, "feasible": res.feasible, "multi_value": res.multi_value, "lp": res.lp,
        "optimal": describe("optimal", res.optimal, "constrained"),
        "deterministic": describe("deterministic", res.deterministic, "constrained_deterministic"),
        "safest": describe("safest", res.safest, "max_safety"),
        "pareto": res.pareto, "certificate": res.certificate.as_dict(),
    }
    if res.optimal is not None and res.deterministic is not None:
        out["deterministic"]["gap"] = res.deterministic.cost - res.optimal.cost
        out["deterministic"]["note"] = ("the cheapest deterministic Pareto vertex meeting p; a deterministic "
                                        "scheduler off the Pareto vertices can be cheaper")
    if res.feasible:
        b = Bounds.of_dict(res.checked["optimal"]["safety"])
        verdict = "holds" if b.lower >= threshold else ("violated" if b.upper < threshold else "inconclusive")
        clause = (f"cheapest scheduler with P[!crash U goal] >= {threshold:.10g}: safety in [{b.lower:.6f}, "
                  f"{b.upper:.6f}], expected cost {res.optimal.cost:.6f}")
        if not res.lp["optimality_confirmed"]:
            verdict = "inconclusive" if verdict == "holds" else verdict
            clause += " (its safety is certified, its optimality is not: neither Storm's multi() nor the LP ran)"
        out["_scheduler"] = _sched_ref(out["optimal"]["scheduler"])
    else:
        verdict = "violated" if result.max_safety.upper < threshold else "inconclusive"
        clause = (f"no scheduler meets P[!crash U goal] >= {threshold:.10g}: the best achievable safety is in "
                  f"[{result.max_safety.lower:.6f}, {result.max_safety.upper:.6f}] (safest scheduler exported)")
        out["_scheduler"] = _sched_ref(out["safest"]["scheduler"])
    out["verdict"] = verdict
    out["clause"] = clause
    return out


def _sched_ref(info: dict) -> dict:
    summary = {k: v for k, v in info.items() if k not in ("path", "objective")}
    return {"path": info["path"], "objective": info["objective"], "summary": summary}
