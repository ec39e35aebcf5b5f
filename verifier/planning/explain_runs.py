"""Explanations of stored runs (``twinguard explain``): a verify run folder -- the scheduler its
verdict is about, at the run's estimates, from its start -- and one step of a mission -- the plan
flown at step t, at the logged state and estimates.

A mission step is explained from the logged policy map where one of the run's maps
(``policy_t0.json``, ``policy_final.json``) is the map of that step and covers every state the
policy reaches from there; otherwise the plan is re-made from scratch: the model built at the
logged estimates, the logged state made initial, Storm's min-cost or max-safety scheduler (the one
the step flew) -- what ``twinguard verify NAME.prism --param ... --from-state ...`` computes. The
explanation's ``subject.scheduler.source`` says which.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.jsonread import loads
from twinguard.verifier.core.missionlog import is_mission_log, read_log
from twinguard.verifier.core.options import DEFAULT_PATHS, DEFAULT_PRECISION

from .checker import Checker
from .evaluate import Matcher, default_spec
from .explain import ExplainModel, explain
from .spec import Spec
from .stored import (
    StoredScheduler,
    find_model,
    read_scheduler,
    scheduler_of,
    verdict_reason,
    verdict_scheduler,
    verdict_scheduler_file,
)

EXPLANATION = "explanation.json"  # a verify run's explanation, beside its report.json
MAPS = ("policy_t0.json", "policy_final.json")  # the policy maps a mission keeps


def step_file(t: int) -> str:
    """The explanation file of mission step ``t``."""
    return f"explanation-t{int(t)}.json"


def _spec_of(program, goal: str | None, crash: str | None) -> Spec:
    spec = default_spec(program)
    return Spec(goal=goal or spec.goal, crash=crash or spec.crash, reward=spec.reward, done=spec.done)


def _load(path: Path) -> dict:
    try:
        doc = loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as e:
        raise UsageError(f"{path}: cannot read it as JSON ({e})") from None
    if not isinstance(doc, dict):
        raise UsageError(f"{path} does not hold a JSON object")
    return doc


def explain_verify_run(
    run_dir: Path | None,
    *,
    k: int = DEFAULT_PATHS,
    report: dict | None = None,
    built=None,
    model: Path | None = None,
    constants: dict | None = None,
    spec: Spec | None = None,
    precision: float = DEFAULT_PRECISION,
    documents: dict[str, dict] | None = None,
) -> dict:
    """The explanation of a verify run. ``report``, ``built`` (the model verify built at the
    estimates, its initial state the start) and ``documents`` (its scheduler documents by file name)
    when verify itself explains, before anything is written; otherwise they are read and rebuilt
    from the folder ``run_dir`` and its model -- the NAME.prism beside report.json, else the file
    the report names --, or ``model`` (``constants``: the PRISM file's --const)."""
    if (report is None or documents is None) and run_dir is None:
        raise ValueError("explain_verify_run reads a run folder unless it is given the report and its documents")
    if report is None:
        report = _load(Path(str(run_dir)) / "report.json")
    if documents is not None:
        name = verdict_scheduler(report)
        if name is None or name not in documents:
            raise UsageError("the verification has no scheduler its verdict is about")
        sched_path, why = Path(name), verdict_reason(report)
        stored = scheduler_of(documents[name], name)
    else:
        sched_path, why = verdict_scheduler_file(report, Path(str(run_dir)))
        stored = read_scheduler(sched_path)
    estimates = {k: float(e["value"]) for k, e in (report.get("estimates") or {}).items()}
    if built is None:
        prism = Path(model) if model is not None else _model_of(Path(run_dir or "."), report)
        built = storm.build(prism, constants or {}, values=estimates if estimates else None)
        if report.get("from_state"):
            storm.with_initial_state(
                built.model, built.state_index(report["from_state"], what="report.json: from_state")
            )
    checker = Checker(built.program, spec or _spec_of(built.program, None, None), precision)
    em = ExplainModel.of(built, built.model, checker)
    probs = _match(stored, em, built)
    results = report.get("results") or {}
    max_safety = Bounds.of_dict(results["max_safety"]) if isinstance(results.get("max_safety"), dict) else None
    subject = {
        "kind": "verify",
        "step": None,
        "scheduler": {
            "file": sched_path.name,
            "kind": stored.kind,
            "objective": stored.objective,
            "source": f"the stored scheduler ({why})"
            + (
                "; explained at the run's point estimates, while its verdict is over the credible box"
                if report.get("robust")
                else ""
            ),
        },
        "model": Path(built.source).name,
        "estimates": estimates,
        "from_state": built.valuation_of(em.start),
        "reported_verdict": report.get("safety_verdict"),
    }
    return explain(em, probs, float(report["threshold"]), subject=subject, k=k, max_safety=max_safety)


def _model_of(run_dir: Path, report: dict) -> Path:
    """The run's model: the NAME.prism beside report.json, else the PRISM file verify was given."""
    try:
        return find_model(run_dir)
    except UsageError:
        recorded = (report.get("model") or {}).get("prism")
        if isinstance(recorded, str) and Path(recorded).is_file():
            return Path(recorded)
        raise


def _match(stored: StoredScheduler, em: ExplainModel, built, *, single: bool = False) -> np.ndarray:
    spec = em.checker.spec
    done = em.arrays.labels[spec.goal] | em.arrays.labels[spec.crash]
    return Matcher(stored, built.variables).probs(em.table, em.arrays, done, em.start, single=single)


def mission_log(run_dir: Path) -> Path:
    """The mission log of a run folder: mission.jsonl, else its one *.jsonl mission log."""
    if (run_dir / "mission.jsonl").is_file():
        return run_dir / "mission.jsonl"
    logs = [p for p in sorted(run_dir.glob("*.jsonl")) if is_mission_log(p)]
    if len(logs) != 1:
        raise UsageError(
            f"{run_dir}: {'no' if not logs else str(len(logs))} mission log(s) in this folder",
            hint="give the folder of one `twinguard monitor` run",
        )
    return logs[0]


def _logged_map(run_dir: Path, t: int, em: ExplainModel, built) -> tuple[np.ndarray, str] | None:
    """The step's policy from a logged map that is that step's and complete from its state; None else."""
    for name in MAPS:
        path = run_dir / name
        if not path.is_file():
            continue
        doc = _load(path)
        objective = str(doc.get("objective", ""))
        if not objective.endswith(f" at t={t}") or not isinstance(doc.get("states"), list):
            continue
        variables = [str(v) for v in doc.get("variables", [])][:-1]
        table = {tuple(int(x) for x in row[:-1]): {str(row[-1]): 1.0} for row in doc["states"]}
        for row_index, dist in doc.get("mixed") or []:
            table[tuple(int(x) for x in doc["states"][row_index][:-1])] = {str(a): float(p) for a, p in dist.items()}
        stored = StoredScheduler(str(path), "policy map", objective, variables, table, None)
        try:
            return _match(stored, em, built, single=True), f"the logged policy map {name} ({objective})"
        except UsageError:  # the map does not cover every state the policy reaches from there
            continue
    return None


def explain_mission_step(
    run_dir: Path,
    t: int,
    *,
    k: int = DEFAULT_PATHS,
    precision: float = DEFAULT_PRECISION,
) -> dict:
    """The explanation of the plan flown at step ``t`` of the mission in ``run_dir``."""
    run_dir = Path(run_dir)
    log = mission_log(run_dir)
    header, steps, _, _ = read_log(log, repair=False)
    by_t = {int(r["t"]): r for r in steps if isinstance(r.get("t"), int)}
    if t not in by_t:
        raise UsageError(f"{log}: no step t={t}", hint=f"the log has steps 0..{max(by_t, default=0)}")
    rec = by_t[t]
    plan = rec.get("plan")
    if not isinstance(plan, dict):
        raise UsageError(f"{log}: step t={t} has no plan (its status is {rec.get('status')!r}): nothing was flown")
    name = (header.get("scenario") or {}).get("name")
    prism = run_dir / f"{name}.prism"
    if not prism.is_file():
        raise UsageError(
            f"{run_dir}: no {name}.prism, the mission's model", hint="explain the folder the mission wrote"
        )
    estimates = {p: float(v) for p, v in (rec.get("estimates") or {}).items()}
    threshold = (header.get("settings") or {}).get("threshold", plan.get("threshold"))
    if isinstance(threshold, bool) or not isinstance(threshold, (int, float)):
        raise UsageError(f"{log}: the log's settings name no threshold", hint="explain a log twinguard monitor wrote")
    constants, labels = _twin_settings(header.get("twin"), log)
    built = storm.build(prism, constants, values=estimates)
    start = built.state_index(rec["state"], what=f"{log}: step t={t}: state")
    storm.with_initial_state(built.model, start)
    spec = _spec_of(built.program, None, None) if labels is None else _twin_spec(built.program, labels)
    checker = Checker(built.program, spec, precision)
    em = ExplainModel.of(built, built.model, checker)
    got = _logged_map(run_dir, t, em, built)
    max_safety = None
    if got is not None:
        probs, source = got
    else:
        probs, source, max_safety = _replanned(em, checker, plan, float(threshold), t)
    subject = {
        "kind": "mission step",
        "step": t,
        "scheduler": {"file": None, "kind": "memoryless", "objective": plan.get("policy"), "source": source},
        "model": prism.name,
        "estimates": estimates,
        "from_state": built.valuation_of(start),
        "reported_verdict": plan.get("verdict"),
        "logged": {k: plan.get(k) for k in ("policy", "route", "verdict", "safety")},
    }
    return explain(em, probs, float(threshold), subject=subject, k=k, max_safety=max_safety)


def _twin_settings(twin: object, log: Path) -> tuple[dict[str, str], dict[str, str | None] | None]:
    """What a PRISM model's mission was built with, from its log's header (``twin``: the twin's
    settings, :meth:`twinguard.generator.twin.Twin.to_data`): the constants and the fixed
    parameters as the build defines them, and the labels and reward; ({}, None) for a scenario's."""
    if twin is None:
        return {}, None
    if not isinstance(twin, dict):
        raise UsageError(f"{log}: the header's twin is not a table", hint="explain a log twinguard monitor wrote")
    constants: dict[str, str] = {}
    for k, v in (twin.get("constants") or {}).items():
        constants[str(k)] = (
            ("true" if v else "false") if isinstance(v, bool) else (str(v) if isinstance(v, int) else repr(float(v)))
        )
    for k, entry in (twin.get("parameters") or {}).items():
        if isinstance(entry, dict) and "value" in entry:  # a fixed parameter: substituted like a constant
            constants[str(k)] = repr(float(entry["value"]))
    labels = twin.get("labels") or {}
    return constants, {k: labels.get(k) for k in ("goal", "crash", "done", "reward")}


def _twin_spec(program, labels: dict[str, str | None]) -> Spec:
    """The twin's labels and reward, without ``done`` where the model has no such label (as the
    monitor flew it)."""
    base = Spec()
    spec = Spec(
        goal=labels["goal"] or base.goal,
        crash=labels["crash"] or base.crash,
        reward=labels["reward"] or base.reward,
        done=labels["done"],
    )
    return spec if not spec.done or program.has_label(spec.done) else spec.without_done()


def _replanned(em: ExplainModel, checker: Checker, plan: dict, threshold: float, t: int):
    """(probs, source, Pmax): the step's scheduler made again by Storm at the logged estimates."""
    policy = plan.get("policy")
    if policy not in ("min_cost", "max_safety") or plan.get("route") in ("robust",):
        raise UsageError(
            f"step t={t} flew the {policy!r} policy (route {plan.get('route')!r}), which only its logged map "
            "could give, and no logged map of that step covers it",
            hint="explain a step that flew the min-cost or max-safety policy",
        )
    analysis = checker.analyse(em.mdp, threshold)
    sched = analysis.scheduler if policy == "min_cost" else analysis.safest
    rows = em.arrays.groups[:-1] + storm.scheduler_choices(sched, em.arrays.n_states)
    probs = np.zeros(em.arrays.matrix.shape[0])
    probs[rows] = 1.0
    source = (
        f"re-planned from scratch at the logged estimates and state: Storm's {policy.replace('_', '-')} scheduler "
        "(as `twinguard verify NAME.prism --param ... --from-state ...` computes it)"
    )
    if plan.get("route") == "pipelined":
        source += (
            "; the step's route was pipelined: the engine flew the min-cost policy of the estimate before, "
            "which the log does not keep"
        )
    return probs, source, analysis.max_safety
