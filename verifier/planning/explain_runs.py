"""Explanations of stored runs (``twinguard explain``): a verify run folder -- the scheduler its
verdict is about, at the run's estimates, from its start -- and one step of a mission -- the plan
flown at step t, at the logged state and estimates.

A mission step's model and policy are reconstructed by :mod:`.mission_step` (as ``twinguard
evaluate --step`` does): from the logged policy map where one of the run's maps is the map of that
step and covers every state the policy reaches from there, otherwise made again from scratch at the
logged estimates and state. The explanation's ``subject.scheduler.source`` says which.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.options import DEFAULT_PATHS, DEFAULT_PRECISION

from .checker import Checker
from .evaluate import Matcher, default_spec
from .explain import ExplainModel, explain
from .mission_step import load_json, read_step, step_model, step_policy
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


def step_file(t: int) -> str:
    """The explanation file of mission step ``t``."""
    return f"explanation-t{int(t)}.json"


def _spec_of(program, goal: str | None, crash: str | None) -> Spec:
    spec = default_spec(program)
    return Spec(goal=goal or spec.goal, crash=crash or spec.crash, reward=spec.reward, done=spec.done)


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
        report = load_json(Path(str(run_dir)) / "report.json")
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


def _match(stored: StoredScheduler, em: ExplainModel, built) -> np.ndarray:
    spec = em.checker.spec
    done = em.arrays.labels[spec.goal] | em.arrays.labels[spec.crash]
    return Matcher(stored, built.variables).probs(em.table, em.arrays, done, em.start)


def explain_mission_step(
    run_dir: Path,
    t: int,
    *,
    k: int = DEFAULT_PATHS,
    precision: float = DEFAULT_PRECISION,
) -> dict:
    """The explanation of the plan flown at step ``t`` of the mission in ``run_dir``."""
    step = read_step(Path(run_dir), t)
    model = step_model(step, precision)
    policy = step_policy(step, model)
    plan = step.plan
    subject = {
        "kind": "mission step",
        "step": t,
        "scheduler": {"file": None, "kind": "memoryless", "objective": plan.get("policy"), "source": policy.source},
        "model": step.prism.name,
        "estimates": step.estimates,
        "from_state": model.built.valuation_of(model.start),
        "reported_verdict": plan.get("verdict"),
        "logged": {k: plan.get(k) for k in ("policy", "route", "verdict", "safety")},
    }
    return explain(model.em, policy.probs, step.threshold, subject=subject, k=k, max_safety=policy.max_safety)
