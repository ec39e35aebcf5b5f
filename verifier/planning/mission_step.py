"""One logged step of a mission, reconstructed: its model and the policy it flew. ``twinguard
explain RUN_DIR --step T`` and ``twinguard evaluate RUN_DIR --step T`` both start here.

:func:`read_step` reads the step from the folder's mission log (its state, estimates and plan, the
mission's threshold, the twin's constants and labels from the header) and refuses what cannot be
reconstructed: a folder without a log or without its model, a step the log does not have, a step
without a plan. :func:`step_model` builds the model at the step's estimates with the logged state
initial. :func:`step_policy` gives the step's policy on that model: from a logged policy map where
one of the run's maps (``policy_t0.json``, ``policy_final.json``) is the map of that step and
covers every state the policy reaches from there; otherwise made again from scratch by Storm (the
min-cost or max-safety scheduler the step flew) -- what ``twinguard verify NAME.prism --param ...
--from-state ...`` computes. Its ``source`` says which.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order

from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.jsonread import loads
from twinguard.verifier.core.missionlog import is_mission_log, read_log

from .checker import Checker
from .evaluate import Matcher, default_spec
from .explain import ExplainModel
from .spec import Spec
from .stored import StoredScheduler

MAPS = ("policy_t0.json", "policy_final.json")  # the policy maps a mission keeps


def load_json(path: Path) -> dict:
    """A JSON object read from ``path`` (errors name the file)."""
    try:
        doc = loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as e:
        raise UsageError(f"{path}: cannot read it as JSON ({e})") from None
    if not isinstance(doc, dict):
        raise UsageError(f"{path} does not hold a JSON object")
    return doc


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


@dataclass(frozen=True)
class LoggedStep:
    """Step ``t`` of the mission in ``run_dir`` as its log has it."""

    run_dir: Path
    log: Path
    t: int
    record: dict[str, Any]
    plan: dict[str, Any]
    header: dict[str, Any]
    prism: Path
    estimates: dict[str, float]
    threshold: float
    constants: dict[str, str]  # the twin's constants and fixed parameters, as the build defines them
    labels: dict[str, str | None] | None  # the twin's labels and reward; None for a scenario's mission
    before: dict[str, Any] | None = None  # the record of step t-1 where it has a plan

    @property
    def state(self) -> dict[str, int]:
        return dict(self.record["state"])

    def spec(self, program) -> Spec:
        """The labels and reward the mission flew with on its model."""
        return default_spec(program) if self.labels is None else _twin_spec(program, self.labels)


def read_step(run_dir: Path, t: int, command: str = "explain") -> LoggedStep:
    """Step ``t`` of the mission in ``run_dir`` (errors name the folder or the log, and the step;
    their hints say what to give ``command``)."""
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
            f"{run_dir}: no {name}.prism, the mission's model", hint=f"{command} the folder the mission wrote"
        )
    threshold = (header.get("settings") or {}).get("threshold", plan.get("threshold"))
    if isinstance(threshold, bool) or not isinstance(threshold, (int, float)):
        raise UsageError(
            f"{log}: the log's settings name no threshold", hint=f"{command} a log twinguard monitor wrote"
        )
    constants, labels = _twin_settings(header.get("twin"), log, command)
    return LoggedStep(
        run_dir=run_dir,
        log=log,
        t=t,
        record=rec,
        plan=plan,
        header=header,
        prism=prism,
        estimates={p: float(v) for p, v in (rec.get("estimates") or {}).items()},
        threshold=float(threshold),
        constants=constants,
        labels=labels,
        before=by_t[t - 1] if isinstance(by_t.get(t - 1, {}).get("plan"), dict) else None,
    )


@dataclass(frozen=True)
class StepModel:
    """The step's model built at its estimates, the logged state initial, with its checker."""

    built: Any  # storm.BuiltModel
    start: int
    checker: Checker
    em: ExplainModel


def step_model(step: LoggedStep, precision: float, record: dict[str, Any] | None = None) -> StepModel:
    """The model of ``step`` (or of its log's ``record``, another step): built at the step's
    estimates, its logged state made initial."""
    rec = step.record if record is None else record
    estimates = {p: float(v) for p, v in (rec.get("estimates") or {}).items()}
    built = storm.build(step.prism, step.constants, values=estimates)
    start = built.state_index(rec["state"], what=f"{step.log}: step t={rec.get('t')}: state")
    storm.with_initial_state(built.model, start)
    checker = Checker(built.program, step.spec(built.program), precision)
    return StepModel(built, start, checker, ExplainModel.of(built, built.model, checker))


@dataclass(frozen=True)
class StepPolicy:
    """The step's policy on its :class:`StepModel`: one probability per choice, where it comes
    from, whether it is the policy the step flew to the last choice (a logged map) or made again,
    and Storm's Pmax at the step where it was computed (None from a map)."""

    probs: np.ndarray
    source: str
    logged_map: bool
    max_safety: Bounds | None


def match(stored: StoredScheduler, model: StepModel, *, single: bool = False) -> np.ndarray:
    """``stored`` on the step's model: one probability per choice (errors name an uncovered state)."""
    em = model.em
    spec = em.checker.spec
    done = em.arrays.labels[spec.goal] | em.arrays.labels[spec.crash]
    return Matcher(stored, model.built.variables).probs(em.table, em.arrays, done, em.start, single=single)


def step_policy(step: LoggedStep, model: StepModel, command: str = "explain") -> StepPolicy:
    """The policy flown at ``step`` on ``model`` (the module docstring says from where)."""
    got = _logged_map(step, model)
    if got is not None:
        return StepPolicy(got[0], got[1], True, None)
    if step.plan.get("route") == "pipelined" and step.before is not None:
        return _pipelined(step, model)
    probs, source, max_safety = _replanned(model, step.plan, step.threshold, step.t, command)
    return StepPolicy(probs, source, False, max_safety)


def _pipelined(step: LoggedStep, model: StepModel) -> StepPolicy:
    """A pipelined step flew the min-cost policy of the step before it (the engine's solution at
    that step's estimates, from its state): Storm's min-cost scheduler made again there, on the
    step's model."""
    before = step.before
    assert before is not None  # (the caller's check)
    there = step_model(step, model.checker.precision, before)
    sched = there.checker.scheduler(there.em.mdp, "min_cost")
    arrays = there.em.arrays
    rows = arrays.groups[:-1] + storm.scheduler_choices(sched, arrays.n_states)
    probs = np.zeros(arrays.matrix.shape[0])
    probs[rows] = 1.0
    t0 = before.get("t")
    here = there.built.state_index(step.state, what=f"{step.log}: step t={step.t}: state")
    # the policy from the step's own state: the engine flies it wherever the step before led
    table = policy_table(there, probs, f"{step.log}: the min-cost policy of step t={t0}", "min_cost", here)
    source = (
        f"re-planned from scratch at the estimates and state of step t={t0}: the step's route was pipelined, "
        f"it flew the min-cost policy of step t={t0}, here Storm's min-cost scheduler there (as `twinguard "
        f"verify NAME.prism --param ... --from-state ...` with step t={t0}'s estimates and state computes it)"
    )
    return StepPolicy(match(table, model), source, False, None)


def policy_table(
    model: StepModel, probs: np.ndarray, path: str, objective: str | None, start: int | None = None
) -> StoredScheduler:
    """The policy ``probs`` on ``model`` as a scheduler table -- the valuation of every state it
    reaches from ``start`` (default: the model's start, the step's state) -> {action:
    probability} --, to evaluate it on the model built otherwise (at other parameters); a start it
    does not reach from there is then refused, naming the first state it does not cover."""
    arrays, em = model.em.arrays, model.em
    groups = arrays.groups
    origin = em.start if start is None else int(start)
    Pi = sp.csr_matrix((probs, np.arange(len(probs)), groups), shape=(arrays.n_states, len(probs)))
    reach = breadth_first_order((Pi @ arrays.matrix).tocsr(), origin, directed=True, return_predecessors=False)
    table: dict[tuple, dict[str, float]] = {}
    for s in sorted(int(x) for x in reach):
        lo, hi = int(groups[s]), int(groups[s + 1])
        dist = {(arrays.action_of(c) or f"choice{c - lo}"): float(probs[c]) for c in range(lo, hi) if probs[c] > 0}
        if dist:
            table[tuple(int(x) for x in em.table[s])] = dist
    initial = tuple(int(x) for x in em.table[origin])
    kind = "memoryless randomised" if any(len(d) > 1 for d in table.values()) else "memoryless deterministic"
    return StoredScheduler(path, kind, objective, list(model.built.variables), table, initial)


def _logged_map(step: LoggedStep, model: StepModel) -> tuple[np.ndarray, str] | None:
    """The step's policy from a logged map that is that step's and complete from its state; None else."""
    for name in MAPS:
        path = step.run_dir / name
        if not path.is_file():
            continue
        doc = load_json(path)
        objective = str(doc.get("objective", ""))
        if not objective.endswith(f" at t={step.t}") or not isinstance(doc.get("states"), list):
            continue
        variables = [str(v) for v in doc.get("variables", [])][:-1]
        table = {tuple(int(x) for x in row[:-1]): {str(row[-1]): 1.0} for row in doc["states"]}
        for row_index, dist in doc.get("mixed") or []:
            table[tuple(int(x) for x in doc["states"][row_index][:-1])] = {str(a): float(p) for a, p in dist.items()}
        stored = StoredScheduler(str(path), "policy map", objective, variables, table, None)
        try:
            return match(stored, model, single=True), f"the logged policy map {name} ({objective})"
        except UsageError:  # the map does not cover every state the policy reaches from there
            continue
    return None


def _twin_settings(twin: object, log: Path, command: str) -> tuple[dict[str, str], dict[str, str | None] | None]:
    """What a PRISM model's mission was built with, from its log's header (``twin``: the twin's
    settings, :meth:`twinguard.generator.twin.Twin.to_data`): the constants and the fixed
    parameters as the build defines them, and the labels and reward; ({}, None) for a scenario's."""
    if twin is None:
        return {}, None
    if not isinstance(twin, dict):
        raise UsageError(f"{log}: the header's twin is not a table", hint=f"{command} a log twinguard monitor wrote")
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


def _replanned(model: StepModel, plan: dict, threshold: float, t: int, command: str) -> tuple[np.ndarray, str, Bounds]:
    """(probs, source, Pmax): the step's scheduler made again by Storm at the logged estimates."""
    policy = plan.get("policy")
    if policy not in ("min_cost", "max_safety") or plan.get("route") in ("robust",):
        raise UsageError(
            f"step t={t} flew the {policy!r} policy (route {plan.get('route')!r}), which only its logged map "
            "could give, and no logged map of that step covers it",
            hint=f"{command} a step that flew the min-cost or max-safety policy",
        )
    em = model.em
    analysis = model.checker.analyse(em.mdp, threshold)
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
