"""verify, end to end: scenario (or PRISM file) -> model built once -> estimates -> instantiate ->
check -> schedulers -> certificate -> the report as data (``twinguard.safety-report/1``), with the
scheduler documents and the rendered model, in a :class:`~.verification.Verification`. Nothing is
written to an output folder here: :meth:`Verification.write_files` writes the schedulers and the
model, the reports package the report's own files."""

from __future__ import annotations

import contextlib
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

from twinguard.generator import Scenario, model_files, read_settings, settings_from_estimates
from twinguard.verifier import storm
from twinguard.verifier.core import schemas
from twinguard.verifier.core.bounds import safety_clause, verdict_of
from twinguard.verifier.core.errors import LimitError, ModelError, StormFailure, UsageError
from twinguard.verifier.core.files import write_text
from twinguard.verifier.core.options import (
    DEFAULT_CREDIBILITY,
    DEFAULT_MAX_STATES,
    DEFAULT_METHOD,
    DEFAULT_MODE,
    DEFAULT_PRECISION,
    DEFAULT_THRESHOLD,
    MODES,
    ROBUST,
    check_credibility,
    check_method,
)
from twinguard.verifier.core.runs import json_safe, now, version

from . import schedulers
from ._robust_report import robust_section
from .checker import Checker
from .constrained_report import constrained_section
from .estimates import estimates_for
from .exact import check_exact_options, check_exact_size, exact_clause, make_exact
from .explain_runs import EXPLANATION, explain_verify_run
from .properties import check_properties, overall_verdict, properties_verdict
from .spec import Spec
from .verification import Verification

EXIT_CODES = {"holds": 0, "computed": 0, "violated": 1, "inconclusive": 3, "error": 4}
POLICY_MAP = "policy_map.json"  # the map of the scheduler the verdict is about (a scenario's)


@dataclass
class VerifyOptions:
    estimator: str | None = None  # None: the scenario's
    alpha: float | None = None
    epsilon: float | None = None
    threshold: float | None = None
    fixed: dict[str, float] = field(default_factory=dict)  # parameter -> value (overrides estimator)
    precision: float = DEFAULT_PRECISION
    method: str = DEFAULT_METHOD  # Storm's sound solution method (options.METHODS)
    spec: Spec = field(default_factory=Spec)
    properties: tuple[str, ...] = ()
    constants: dict[str, str] = field(default_factory=dict)
    spec_given: bool = False  # the user named labels/reward explicitly: they must exist
    progress: object = None  # callable(str) told of each stage (the CLI prints it on stderr)
    mode: str = DEFAULT_MODE  # penalty: min expected cost; constrained: min cost s.t. safety >= p
    posteriors: dict = field(default_factory=dict)  # parameter -> risk.Beta replacing the prior
    state: dict | None = None  # verify from this state (variable -> value) instead of the initial one
    max_states: int = DEFAULT_MAX_STATES
    credibility: float | None = None  # robust estimator: the credible box's mass (None: the scenario's)
    explain: bool = True  # write explanation.json: crash paths, critical states, a witness (explain.py)
    exact: bool = False  # rational arithmetic end to end (penalty mode: planning.exact)

    def say(self, stage: str) -> None:
        if callable(self.progress):
            self.progress(stage)


def _from_state(built, mdp, opts: VerifyOptions):
    """Make ``--from-state`` (if given) the MDP's initial state; its full valuation, or None."""
    if not opts.state:
        return None
    index = built.state_index(opts.state, what="--from-state")
    storm.with_initial_state(mdp, index)
    return built.valuation_of(index)


def _safety_spec(built, opts: VerifyOptions, scenario, source: str) -> tuple[Spec, bool]:
    """The spec to check with, and whether the model has its labels and reward at all."""
    spec = opts.spec
    has_safety = storm.has_labels_and_reward(built.program, (spec.goal, spec.crash), spec.reward)
    if spec.done and not built.program.has_label(spec.done):
        spec = spec.without_done()
    if opts.spec_given and not has_safety:
        Checker(built.program, spec, opts.precision, opts.method)  # raises, naming the missing label
    if scenario is None and not has_safety and not opts.properties:
        raise UsageError(
            f"{source} has no \"{opts.spec.goal}\"/\"{opts.spec.crash}\" labels and reward "
            f"\"{opts.spec.reward}\" to check safety and cost with",
            hint="name them with --goal-label/--crash-label/--reward, or give --property",
        )
    return spec, has_safety


def _plan(
    built,
    mdp,
    spec: Spec,
    opts: VerifyOptions,
    threshold: float,
    documents: dict,
    scenario,
    timings: dict,
    exact_mdp=None,
):
    """(analysis, scheduler info, policy map info, constrained section): the checks, the
    certificate and the schedulers' documents (added to ``documents``); with ``exact_mdp`` (the MDP
    built exactly) the values and the verdict exact (:mod:`.exact`)."""
    opts.say("checking safety and cost, certifying the schedulers")
    checker = Checker(built.program, spec, opts.precision, opts.method)
    result = checker.analyse(mdp, threshold)
    if exact_mdp is not None:
        opts.say("checking safety and cost in exact arithmetic")
        make_exact(result, checker, exact_mdp, mdp)
    timings.update(result.timings)
    name = "scheduler_min_cost.json" if opts.mode == "constrained" else "scheduler.json"
    documents[name], summary = schedulers.scheduler_document(
        result.induced, built.program, built.variables, objective="min_cost"
    )
    sched_info = {"path": name, "objective": "min_cost", "summary": summary}
    policy_map = constrained = None
    if opts.mode == "constrained":  # the map of the scheduler the verdict is about
        opts.say("constrained planning: Pareto search, multi(), LP, certificates")
        constrained = constrained_section(
            built, mdp, spec, opts.precision, result, threshold, documents, timings, policy_map=scenario is not None
        )
        sched_info = constrained.pop("_scheduler")
        policy_map = constrained.pop("_policy_map")
    elif scenario is not None:
        documents[POLICY_MAP], policy_map = schedulers.policy_map_document(
            mdp, result.scheduler, built, objective="min_cost"
        )
    return result, sched_info, policy_map, constrained


def _penalty_hint(result, threshold: float) -> str | None:
    """Penalty mode answers "does the cheapest plan (failure priced in) meet p?"; when it does not
    but some scheduler may, say that constrained mode answers the other question."""
    if result is None or result.verdict == "holds" or not result.feasible:
        return None
    safest = result.safest_scheduler_safety
    who = (
        "the max-safety scheduler reaches it"
        if verdict_of(safest, threshold) == "holds"
        else f"max safety is in [{result.max_safety.lower:.6f}, {result.max_safety.upper:.6f}]"
    )
    return (
        f"the min-cost scheduler trades safety for cost, but {who}: `--mode constrained` finds the "
        f"cheapest scheduler with P[!crash U goal] >= {threshold:g}"
    )


def _verdict(result, constrained, properties: list[dict], threshold: float, mode: str) -> dict:
    """The verdicts and their lines: ``verdict`` (what the exit code says: the worst of safety and
    the bounded properties, or error), ``safety_verdict`` with the headline ``verdict_line`` (about
    the safety question alone), ``properties_verdict`` with its own ``properties_line``, a ``hint``."""
    safety_verdict = result.verdict if result else None
    cert_ok = result.certificate.ok if result else True
    if constrained is not None:
        safety_verdict = constrained["verdict"]
        cert_ok = cert_ok and constrained["certificate"]["ok"]
    verdict = overall_verdict(safety_verdict, properties, cert_ok)
    props_verdict = properties_verdict(properties)
    hint = _penalty_hint(result, threshold) if mode == "penalty" else None
    bounded = [p for p in properties if p["verdict"]]
    props_line = None
    if bounded and props_verdict is not None:  # (one is never without the other)
        failing = [p["property"] for p in bounded if p["verdict"] != "holds"]
        props_line = (
            f"Properties: {props_verdict.upper()} -- {len(bounded) - len(failing)} of {len(bounded)} "
            f"bounded properties hold" + (f"; not: {', '.join(failing)}" if failing else "")
        )
    out = {
        "verdict": verdict,
        "safety_verdict": safety_verdict,
        "properties_verdict": props_verdict,
        "properties_line": props_line,
        "hint": hint,
    }
    if verdict == "error":
        out["verdict_line"] = (
            "Verdict: ERROR -- the certificate found a disagreement between Storm and the re-check (see report)"
        )
        return out
    if safety_verdict is None:  # no safety question (a PRISM file without its labels): the properties'
        out["verdict_line"] = f"Verdict: {(props_verdict or 'computed').upper()} -- no safety question; " + (
            props_line or "values computed, no property had a bound"
        )
        return out
    if constrained is not None:
        clause = constrained["clause"]
    elif result.exact is not None:
        clause = exact_clause(result.verdict, result.exact["scheduler_safety"], threshold)
    else:
        clause = safety_clause(result.verdict, result.scheduler_safety.as_dict(), threshold)
        if not result.feasible:
            clause += f"; no scheduler can meet it (max safety {result.max_safety.upper:.6f})"
    out["verdict_line"] = f"Verdict: {safety_verdict.upper()} -- {clause}"
    return out


def _certificate(result, constrained) -> dict | None:
    if result is None:
        return None
    cert = result.certificate
    if constrained is not None:
        checks = cert.checks + constrained["certificate"]["checks"]
        return {"ok": all(c["ok"] for c in checks), "checks": checks}
    return cert.as_dict()


def _threshold(opts: VerifyOptions, scenario) -> float:
    """--threshold, else the scenario's (or the generated .props file's), else the default."""
    threshold = (
        opts.threshold if opts.threshold is not None else (scenario.verify.threshold if scenario else DEFAULT_THRESHOLD)
    )
    if not 0.0 <= threshold <= 1.0:
        raise UsageError(f"--threshold must be a probability in [0, 1], got {threshold}")
    return threshold


def with_settings_of(prism: Path, parameters: list[str], opts: VerifyOptions) -> tuple[VerifyOptions, dict | None]:
    """A PRISM file twinguard generated has its scenario's settings in the ``.props`` beside it:
    the threshold (unless --threshold is given) and the parameters' values (unless the user chose
    an estimator, or gave the parameter a value or a posterior), so that verifying the generated
    files gives the scenario's verdict. Returns the options and what was taken from where."""
    path = Path(prism).with_suffix(".props")
    settings = read_settings(path) if path.is_file() else None
    if settings is None:
        return opts, None
    taken, threshold, fixed = [], opts.threshold, dict(opts.fixed)
    if threshold is None and settings.threshold is not None:
        threshold = settings.threshold
        taken.append("threshold")
    if opts.estimator in (None, "fixed"):
        for name, value in settings.values.items():
            if name in parameters and name not in fixed and name not in opts.posteriors:
                fixed[name] = value
                taken.append(name)
    if not taken:
        return opts, None
    opts.say(f"settings from {path.name}: {', '.join(taken)}")
    return replace(opts, threshold=threshold, fixed=fixed), {"file": str(path), "taken": taken}


def verify_built(
    built: storm.BuiltModel,
    opts: VerifyOptions,
    *,
    estimates: dict,
    scenario: Scenario | None = None,
    source: str,
    render_seconds: float = 0.0,
    exact_mdp: storm.Model | None = None,
) -> Verification:
    """Everything after the build (``built``: a plain MDP at the estimates): checks, certificate,
    the schedulers' documents, the report as data. ``exact_mdp``: the MDP built exactly
    (``--exact``)."""
    t_total = time.perf_counter()
    threshold = _threshold(opts, scenario)
    t0 = time.perf_counter()
    mdp = built.model
    from_state = _from_state(built, mdp, opts)
    timings = {"render": render_seconds, "build": built.build_seconds, "instantiate": time.perf_counter() - t0}
    spec, has_safety = _safety_spec(built, opts, scenario, source)
    if opts.mode not in MODES:
        raise UsageError(f"unknown mode {opts.mode!r}", hint=f"use {' or '.join(MODES)}")
    result = sched_info = policy_map = constrained = None
    documents: dict[str, dict] = {}
    if has_safety or scenario is not None:
        result, sched_info, policy_map, constrained = _plan(
            built, mdp, spec, opts, threshold, documents, scenario, timings, exact_mdp
        )
    t0 = time.perf_counter()
    properties = check_properties(built, mdp, opts.precision, opts.method)
    if opts.properties:
        timings["properties"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_total + built.build_seconds + render_seconds
    verdicts = _verdict(result, constrained, properties, threshold, opts.mode)
    report = {
        "schema": schemas.REPORT,
        "created": now(),
        "model": {
            "name": scenario.name if scenario else Path(source).stem,
            "source": source,
            "scenario": scenario.path if scenario else None,
            "prism": built.source,
            **built.size,
            "parameters": built.parameter_names,
            "shortest_mission": scenario.spec.get("shortest_mission") if scenario else None,
        },
        "estimates": estimates,
        "from_state": from_state,
        "threshold": threshold,
        "mode": opts.mode,
        "results": result.results() if result else None,
        "constrained": constrained,
        "properties": properties,
        **verdicts,
        "certificate": _certificate(result, constrained),
        "scheduler": sched_info,
        "policy_map": POLICY_MAP if policy_map else None,
        "scenario": scenario.report_context() if scenario else None,
        "timings": timings,
        "versions": {"twinguard": version(), **storm.versions()},
        "precision": opts.precision,
    }
    if opts.method != DEFAULT_METHOD:  # the default's reports stay as they were
        report["method"] = opts.method
    if opts.exact:
        report["exact"] = True
    return Verification(report, documents)


def _check_method(opts: VerifyOptions, scenario: Scenario | None) -> None:
    """``--method`` is one of Storm's sound methods, and applies to the checks it governs: the
    constrained mode's multi-objective query and LP, and the robust estimator's robust value
    iteration, have solvers of their own that it would not reach."""
    check_method(opts.method)
    if opts.method == DEFAULT_METHOD:
        return
    robust = (opts.estimator or (scenario.verify.estimator if scenario else None)) == ROBUST
    if opts.mode == "constrained" or robust:
        what = (
            "--mode constrained (multi-objective query and LP)"
            if opts.mode == "constrained"
            else "--estimator robust (robust value iteration)"
        )
        raise UsageError(
            f"--method {opts.method} sets Storm's solver for penalty-mode checks; {what} has solvers of its own",
            hint=f"leave --method at {DEFAULT_METHOD} with {what.split(' (')[0]}",
        )


def _verify_file(
    prism: Path,
    opts: VerifyOptions,
    *,
    scenario: Scenario | None,
    source: str,
    render_seconds: float = 0.0,
) -> Verification:
    """Parse, estimate the parameters, build once at the estimates (the values substituted
    everywhere in the model and the properties), verify."""
    _check_method(opts, scenario)
    check_exact_options(
        exact=opts.exact,
        mode=opts.mode,
        estimator=opts.estimator or (scenario.verify.estimator if scenario else None),
        method=opts.method,
        properties=opts.properties,
    )
    opts.say(f"parsing {prism.name if scenario else prism}")
    program = storm.define_constants(storm.parse_program(prism), opts.constants, str(prism))
    storm.check_structure_defined(program, str(prism))
    parameters = storm.parameter_names(program)
    settings = None
    if scenario is None:
        opts, settings = with_settings_of(prism, parameters, opts)
    estimates = estimates_for(
        scenario,
        parameters,
        estimator=opts.estimator,
        alpha=opts.alpha,
        epsilon=opts.epsilon,
        fixed=opts.fixed,
        posteriors=opts.posteriors,
        source=None if scenario else Path(prism).name,
    )
    opts.say(f"building {Path(prism).name} at the estimates")
    built = storm.build(
        prism, opts.constants, opts.properties, program=program, values={k: e["value"] for k, e in estimates.items()}
    )
    if built.size["states"] > opts.max_states:
        raise LimitError(
            f"the model has {built.size['states']:,} states, more than --max-states {opts.max_states:,}",
            file=scenario.path if scenario else str(prism),
            hint="raise --max-states to check it",
        )
    exact_mdp = None
    if opts.exact:
        check_exact_size(built.size["states"], scenario.path if scenario else str(prism))
        opts.say(f"building {Path(prism).name} in exact arithmetic")
        t0 = time.perf_counter()
        exact_mdp = storm.build_exact(program, built.valuation or {}, str(prism), list(built.properties.values()))
        built.build_seconds += time.perf_counter() - t0
    done = verify_built(
        built,
        opts,
        estimates=estimates,
        scenario=scenario,
        source=source,
        render_seconds=render_seconds,
        exact_mdp=exact_mdp,
    )
    report = done.report
    report["settings"] = settings
    if (opts.estimator or (scenario.verify.estimator if scenario else None)) == ROBUST:
        credibility = (
            opts.credibility
            if opts.credibility is not None
            else (getattr(scenario.verify, "credibility", DEFAULT_CREDIBILITY) if scenario else DEFAULT_CREDIBILITY)
        )
        robust_section(
            prism,
            program,
            opts,
            estimates,
            report["threshold"],
            done.documents,
            report,
            check_credibility(credibility),
        )
    if opts.explain and report["results"] is not None:
        opts.say("explaining the verdict: crash paths, critical states, witness")
        t0 = time.perf_counter()
        try:
            explanation = explain_verify_run(
                None, report=report, built=built, spec=_explained_spec(built, opts), documents=done.documents
            )
        except (ModelError, StormFailure) as e:  # Storm cannot explain this chain: the verdict stands without
            report["explanation_omitted"] = str(e)
            opts.say(f"no explanation: {e}")
        else:
            done.documents[EXPLANATION] = json_safe(explanation)  # written with the schedulers, on request
        report["timings"]["explain"] = time.perf_counter() - t0
    return done


def _explained_spec(built, opts: VerifyOptions) -> Spec:
    """The labels the verdict was checked with (without ``done`` where the model has no such label)."""
    spec = opts.spec
    return spec if not spec.done or built.program.has_label(spec.done) else spec.without_done()


def check_scenario_options(opts: VerifyOptions) -> None:
    """What a scenario cannot take (before any work)."""
    if opts.constants:
        raise UsageError("--const is for PRISM files; a scenario fixes its constants itself")


def verify_scenario(scenario: Scenario, opts: VerifyOptions, work_dir: Path | None = None) -> Verification:
    """The scenario rendered (NAME.prism, and NAME.props with the settings this verification
    uses), then verified. Storm parses the model from a file: it is rendered into ``work_dir``
    (default: a temporary folder, removed again), and the verification keeps both texts."""
    check_scenario_options(opts)
    scenario.check_size(opts.max_states)
    t0 = time.perf_counter()
    parameters = list(scenario.parameters)
    estimates = estimates_for(
        scenario,
        parameters,
        estimator=opts.estimator,
        alpha=opts.alpha,
        epsilon=opts.epsilon,
        fixed=opts.fixed,
        posteriors=opts.posteriors,
    )
    files = model_files(scenario, settings_from_estimates(_threshold(opts, scenario), estimates))
    with _folder(work_dir) as folder:
        for name, text in files.items():
            write_text(folder / name, text)
        prism = folder / f"{scenario.name}.prism"
        done = _verify_file(
            prism, opts, scenario=scenario, source=scenario.path, render_seconds=time.perf_counter() - t0
        )
    done.model_files.update(files)
    done.report["model"]["prism"] = prism.name  # written beside the report (Verification.report_in)
    return done


def verify_prism(path: Path, opts: VerifyOptions) -> Verification:
    return _verify_file(Path(path), opts, scenario=None, source=str(path))


@contextlib.contextmanager
def _folder(work_dir: Path | None) -> Iterator[Path]:
    """``work_dir``, or a temporary folder for the length of the block."""
    if work_dir is not None:
        yield Path(work_dir)
        return
    with tempfile.TemporaryDirectory(prefix="twinguard-verify-") as tmp:
        yield Path(tmp)
