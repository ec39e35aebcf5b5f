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
from pathlib import Path

from twinguard.generator import Scenario, model_files, settings_from_estimates
from twinguard.verifier import storm
from twinguard.verifier.core import schemas
from twinguard.verifier.core.errors import LimitError, ModelError, StormFailure, UsageError
from twinguard.verifier.core.files import write_text
from twinguard.verifier.core.options import (
    DEFAULT_CREDIBILITY,
    DEFAULT_METHOD,
    MODES,
    ROBUST,
    check_credibility,
)
from twinguard.verifier.core.runs import json_safe, now, version

from . import schedulers
from ._report_verdict import certificate_section, verdicts_of
from ._robust_report import robust_section
from .checker import Checker
from .constrained_report import constrained_section
from .estimates import estimates_for
from .exact import check_exact_options, check_exact_size, make_exact
from .explain_runs import EXPLANATION, explain_verify_run
from .properties import check_properties
from .spec import Spec
from .verification import Verification
from .verify_options import VerifyOptions, check_method_scope, check_scenario_options, threshold_of, with_settings_of

EXIT_CODES = {"holds": 0, "computed": 0, "violated": 1, "inconclusive": 3, "error": 4}
POLICY_MAP = "policy_map.json"  # the map of the scheduler the verdict is about (a scenario's)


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
    threshold = threshold_of(opts, scenario)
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
    verdicts = verdicts_of(result, constrained, properties, threshold, opts.mode)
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
        "certificate": certificate_section(result, constrained),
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
    check_method_scope(opts, scenario)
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
    files = model_files(scenario, settings_from_estimates(threshold_of(opts, scenario), estimates))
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
