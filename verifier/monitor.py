"""The monitor loop (the paper, sections 3 and 4.4-4.5): fly the mission one manoeuvre at a time,
learn the damage probabilities from what happens, and re-verify the plan after every step.

One step, from the mission's current state s with the manoeuvre a just decided:

    observe (s, a, s')  ->  Bernoulli trials of a's manoeuvre class (did a panel advance?)
    -> conjugate Beta update -> risk estimate -> instantiate the parametric MDP (built once)
    -> make s' its initial state -> check Pmax / min cost / schedulers -> certificate -> decide a'

Trials. A manoeuvre advances panel 1 with probability q and then panel 2 with the same q (the
model's two sub-steps), so a step is one trial for panel 1 and one for panel 2 -- unless the step
ended in a crash before panel 2's sub-step (the model stops there: a crash with z2 unchanged), in
which case panel 2 was not tried. A trial is y = z' - z in {0, 1}; the posterior of the flown
class goes from Be(a, b) to Be(a + y, b + 1 - y), one trial at a time, panel 1 first.

The log is append-only JSON lines, flushed and fsynced after every record: a header, one record
per step (t = 0 is the plan under the prior), and a summary. A run killed at any point resumes
from its log (``resume=True``) and produces the same records as an uninterrupted run: the
simulation draws the randomness of step t from ``SeedSequence([seed, t])``, so nothing but the
log is needed to continue. Wall-clock fields (:data:`VOLATILE`) are the only difference.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from generator import Scenario, write_model
from generator.errors import CertificateError, TwinguardError, UsageError

from . import __version__, explicit, risk, scheduler, storm
from .analysis import Checker, Spec
from .model import BuiltModel, build, with_initial_state
from .report import _json_safe, now

LOG_SCHEMA = "twinguard.mission-log/1"
VOLATILE = ("time", "timings", "created")      # wall-clock fields: differ between identical runs
MONITOR_ESTIMATORS = ("cvar", "var", "map", "mean", "worst")


class LogError(TwinguardError):
    """A mission log that cannot be resumed (corrupt, from another scenario, other options)."""


class StreamError(TwinguardError):
    """A malformed line in an observation stream."""


# --------------------------------------------------------------------------------------------
# options

@dataclass
class MonitorOptions:
    """What the command line may set; ``None`` takes the scenario's value (or the log's on resume)."""

    estimator: str | None = None
    alpha: float | None = None
    epsilon: float | None = None
    threshold: float | None = None
    mode: str | None = None
    steps: int | None = None
    seed: int | None = None
    true_q: dict[str, float] = field(default_factory=dict)   # overrides the scenario's `true`
    observations: str | None = None     # a JSONL file or "-" (stdin): a live stream instead of simulation
    sensing: str | None = None
    precision: float = 1e-6

    def resolve(self, scenario: Scenario, parameters: list[str]) -> dict:
        """The effective settings (plain data, stored in the log's header)."""
        v, m = scenario.verify, scenario.monitor
        est = self.estimator or v.estimator
        if est not in MONITOR_ESTIMATORS:
            raise UsageError(f"the monitor estimates q from its posterior; estimator {est!r} cannot",
                             hint=f"use one of {', '.join(MONITOR_ESTIMATORS)}")
        missing = [p for p in parameters if p not in scenario.parameters]
        if missing:
            raise UsageError(f"parameter(s) {', '.join(missing)} have no prior in {scenario.path}",
                             hint="give each [parameters.NAME] a prior")
        out = {
            "estimator": est,
            "alpha": self.alpha if self.alpha is not None else v.alpha,
            "epsilon": self.epsilon if self.epsilon is not None else v.epsilon,
            "threshold": self.threshold if self.threshold is not None else v.threshold,
            "mode": self.mode or m.mode,
            "steps": self.steps if self.steps is not None else m.steps,
            "precision": self.precision,
            "sensing": self.sensing or m.sensing,
        }
        if out["mode"] not in ("penalty", "constrained"):
            raise UsageError(f"unknown mode {out['mode']!r}", hint="use penalty or constrained")
        if not isinstance(out["steps"], int) or out["steps"] < 1:
            raise UsageError(f"--steps must be a positive integer, got {out['steps']!r}")
        if self.observations is not None:
            out["source"] = "stream"
            out["observations"] = self.observations
            out["seed"] = self.seed if self.seed is not None else m.seed
            out["true_q"] = None
        else:
            seed = self.seed if self.seed is not None else m.seed
            if seed is None:
                raise UsageError("a simulated mission needs a seed", hint="give --seed N or [monitor] seed")
            true_q = {**scenario.true_values(), **self.true_q}
            unknown = sorted(set(true_q) - set(parameters))
            if unknown:
                raise UsageError(f"true value for {', '.join(unknown)}, which is not a parameter of the model",
                                 hint=f"parameters: {', '.join(parameters)}")
            missing = [p for p in parameters if p not in true_q]
            if missing:
                flags = ", ".join("--true-" + p.replace("_", "-") for p in missing)
                raise UsageError(f"the simulation needs the true value of {', '.join(missing)}",
                                 hint=f"give {flags} or `true = Q` under [parameters.NAME]")
            for k, q in true_q.items():
                if not 0.0 <= q <= 1.0:
                    raise UsageError(f"true {k} = {q} is not a probability")
            out["source"] = "simulation"
            out["seed"] = int(seed)
            out["true_q"] = {k: float(true_q[k]) for k in parameters}
        if out["sensing"] == "strain" and out["source"] == "stream":
            raise UsageError("--sensing strain simulates the sensors; a stream reports states itself",
                             hint="drop --sensing or --observations")
        return out


# --------------------------------------------------------------------------------------------
# the model, built once for any number of missions

class MissionModel:
    """Render + build + parse once; everything a mission step needs, indexed by state."""

    def __init__(self, scenario: Scenario, work_dir: Path, precision: float = 1e-6):
        t0 = time.perf_counter()
        prism, _ = write_model(scenario, work_dir)
        self.render_seconds = time.perf_counter() - t0
        self.scenario = scenario
        self.built: BuiltModel = build(prism, stochastic_by_construction=True)
        self.spec = Spec()
        self.checker = Checker(self.built.program, self.spec, precision)
        self.precision = precision
        self.parameters = list(self.built.parameters)
        self.table = self.built.state_table()
        self.variables = self.built.variables
        mid = {p: 0.5 for p in self.parameters}
        self.structure = explicit.export(self.built.instantiate(mid), labels=("goal", "crash", "done"))
        ex = self.structure
        self.groups = ex.groups
        self.action_names = [ex.action_of(c) or f"choice{c}" for c in range(ex.matrix.shape[0])]
        self.goal = ex.labels["goal"]
        self.crash = ex.labels["crash"]
        self.done = ex.labels["done"] | self.goal | self.crash
        wear = np.array([a == "wear" for a in self.action_names])
        all_wear = np.logical_and.reduceat(wear, self.groups[:-1]) & (np.diff(self.groups) > 0)
        self.intermediate = all_wear & ~self.done       # inside a step: the panel-2 sub-step
        self.manoeuvres = {m.name: m for m in scenario.manoeuvres}
        self.z = (self.variables.index("z1"), self.variables.index("z2"))
        self.fail_level = scenario.damage.failure_level
        self.init = int(self.built.model.initial_states[0])
        self.size = self.built.size
        self._truth: dict[tuple, explicit.Explicit] = {}

    # -- states and actions --
    def valuation(self, s: int) -> dict[str, int]:
        return self.built.valuation_of(s)

    def choices(self, s: int) -> dict[str, int]:
        """action name -> global choice index at state s."""
        return {self.action_names[c]: c for c in range(self.groups[s], self.groups[s + 1])}

    def manoeuvre_of(self, action: str):
        best = None
        for name, m in self.manoeuvres.items():
            if action == name or action.startswith(name + "_"):
                if best is None or len(name) > len(best.name):
                    best = m
        if best is None:
            raise UsageError(f"action {action!r} is not a manoeuvre of the scenario",
                             hint=f"manoeuvres: {', '.join(self.manoeuvres)}")
        return best

    def status(self, s: int) -> str:
        return "goal" if self.goal[s] else ("crash" if self.crash[s] else ("done" if self.done[s] else "flying"))

    # -- dynamics --
    def truth(self, true_q: dict[str, float]) -> explicit.Explicit:
        """The physical asset: the model at the true q, numbered like the parametric model."""
        key = tuple(sorted(true_q.items()))
        if key not in self._truth:
            mdp = self.built.instantiate(true_q, keep_structure=True)
            self._truth[key] = explicit.export(mdp)
        return self._truth[key]

    def sample(self, truth: explicit.Explicit, choice: int, rng: np.random.Generator) -> int:
        """Fly one manoeuvre on the simulated asset: its command, then the panel-2 sub-step."""
        M = truth.matrix
        row = choice
        while True:
            lo, hi = M.indptr[row], M.indptr[row + 1]
            p = M.data[lo:hi]
            cum = np.cumsum(p)
            k = int(np.searchsorted(cum, rng.random() * cum[-1], side="right"))
            nxt = int(M.indices[lo:hi][min(k, hi - lo - 1)])
            if not self.intermediate[nxt]:
                return nxt
            row = int(self.groups[nxt])

    def outcomes(self, choice: int) -> set[int]:
        """The states a manoeuvre can end in (through its sub-step), by the model's structure."""
        M = self.structure.matrix
        out, stack = set(), [choice]
        while stack:
            row = stack.pop()
            for nxt in M.indices[M.indptr[row]:M.indptr[row + 1]]:
                nxt = int(nxt)
                if self.intermediate[nxt]:
                    stack.append(int(self.groups[nxt]))
                else:
                    out.add(nxt)
        return out

    def trials(self, s: int, s_next: int) -> list[int]:
        """The Bernoulli trials a step from s to s_next gives its manoeuvre class: panel 1, then
        panel 2 unless the step crashed before panel 2's sub-step (a crash with z2 unchanged)."""
        i1, i2 = self.z
        a, b = self.table[s], self.table[s_next]
        ys = [int(b[i1] - a[i1])]
        if not (self.crash[s_next] and b[i2] == a[i2]):
            ys.append(int(b[i2] - a[i2]))
        if any(y not in (0, 1) for y in ys):
            raise UsageError(f"a step advanced a panel by {ys} levels; one step advances a panel by at most one")
        return ys


# --------------------------------------------------------------------------------------------
# the plan at one state

@dataclass
class Plan:
    record: dict
    choice: int | None             # global choice index of the decision
    distribution: dict | None      # action -> probability (randomised constrained scheduler)
    mdp: object = None             # the instantiated MDP (initial state = the current state)
    analysis: object = None


def plan_at(mm: MissionModel, s: int, estimates: dict[str, float], settings: dict,
            rng: np.random.Generator) -> Plan:
    """Instantiate, check from s, certify, decide."""
    t = {}
    t0 = time.perf_counter()
    for k, v in estimates.items():
        if not 0.0 < v < 1.0:
            raise UsageError(f"the estimate of {k} is {v}; the monitor needs estimates strictly inside (0, 1)",
                             hint="use priors with alpha, beta > 1 or another estimator")
    mdp = mm.built.instantiate(estimates)
    with_initial_state(mdp, s)
    t["instantiate"] = time.perf_counter() - t0
    threshold = settings["threshold"]
    a = mm.checker.analyse(mdp, threshold)
    t.update(a.timings)
    if not a.certificate.ok:
        bad = [c["check"] for c in a.certificate.checks if not c["ok"]]
        raise CertificateError(f"the certificate failed at state {mm.valuation(s)}: {', '.join(bad)}")
    rec = {"max_safety": a.max_safety.as_dict(), "min_cost": a.min_cost.as_dict(),
           "min_cost_scheduler_safety": a.scheduler_safety.as_dict(),
           "safest_scheduler_safety": a.safest_scheduler_safety.as_dict(),
           "verdict": a.verdict, "certificate_ok": True, "threshold": threshold}
    alert = None
    distribution = None
    t0 = time.perf_counter()
    if settings["mode"] == "constrained":
        from .constrained import Solver

        solver = Solver(mdp, mm.built.program, mm.spec, mm.precision)
        res = solver.solve(threshold, pmax=a.max_safety, penalty_scheduler=a.scheduler, safest_scheduler=a.safest)
        t["constrained"] = time.perf_counter() - t0
        if not res.certificate.ok:
            bad = [c["check"] for c in res.certificate.checks if not c["ok"]]
            raise CertificateError(f"the constrained certificate failed at state {mm.valuation(s)}: {', '.join(bad)}")
        from .storm import Bounds
        ok = res.feasible and Bounds.of_dict(res.checked["optimal"]["safety"]).lower >= threshold
        pol, name = (res.optimal, "constrained") if ok else (res.safest, "max_safety")
        checked = res.checked["optimal" if ok else "safest"]
        rec.update(verdict="holds" if ok else ("violated" if a.max_safety.upper < threshold else "inconclusive"),
                   constrained_cost=res.optimal.cost if res.optimal else None,
                   optimality_confirmed=res.lp.get("optimality_confirmed"))
        # the solver works on the part reachable from s: its own numbering, the same action names
        ex = solver.ex
        lo, hi = ex.groups[ex.init], ex.groups[ex.init + 1]
        probs = pol.probs[lo:hi]
        probs = probs / probs.sum()
        local = int(rng.choice(len(probs), p=probs)) if np.count_nonzero(probs) > 1 else int(np.argmax(probs))
        here = mm.choices(s)
        choice = here[ex.ex.action_of(lo + local)]
        distribution = {ex.ex.action_of(lo + i): float(p) for i, p in enumerate(probs) if p > 0}
        safety, cost = checked["safety"], checked["cost"]
        if not ok:
            alert = _alert(a, threshold, settings["mode"])
    else:
        if a.verdict == "holds":
            sched, name = a.scheduler, "min_cost"
            safety, cost = a.scheduler_safety.as_dict(), a.scheduler_cost.as_dict()
        else:
            alert = _alert(a, threshold, settings["mode"])
            sched, name = a.safest, "max_safety"
            safety = a.safest_scheduler_safety.as_dict()
            cost = mm.checker.value(a.safest_induced, "dtmc_cost").as_dict()
        choice = int(mm.groups[s] + sched.get_choice(s).get_deterministic_choice())
    t["decide"] = time.perf_counter() - t0
    rec.update(policy=name, safety=safety, expected_cost_to_go=cost, alert=alert)
    return Plan(record={"plan": rec, "timings": t}, choice=choice, distribution=distribution, mdp=mdp, analysis=a)


def _alert(a, threshold: float, mode: str) -> dict:
    if a.max_safety.upper < threshold:
        kind = "no_safe_scheduler"
        msg = (f"no scheduler meets P[!crash U goal] >= {threshold:g} from here: the best achievable safety is "
               f"in [{a.max_safety.lower:.6f}, {a.max_safety.upper:.6f}]; flying the safest scheduler")
    elif a.max_safety.lower < threshold:
        kind = "inconclusive"
        msg = (f"the best achievable safety [{a.max_safety.lower:.6f}, {a.max_safety.upper:.6f}] straddles "
               f"the threshold {threshold:g}; flying the safest scheduler")
    else:
        kind = "min_cost_unsafe"
        msg = (f"the min-cost scheduler's safety [{a.scheduler_safety.lower:.6f}, {a.scheduler_safety.upper:.6f}] "
               f"is below {threshold:g} although a safer scheduler exists; flying the safest scheduler"
               + (" (--mode constrained flies the cheapest safe one)" if mode == "penalty" else ""))
    return {"kind": kind, "message": msg}


# --------------------------------------------------------------------------------------------
# the mission log

def _scenario_digest(scenario: Scenario) -> str:
    try:
        return hashlib.sha256(Path(scenario.path).read_bytes()).hexdigest()
    except OSError:
        return hashlib.sha256(repr(scenario).encode()).hexdigest()


class MissionLog:
    """Append-only JSON lines; every record is flushed and fsynced before the loop goes on."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "a", encoding="utf-8")

    def write(self, record: dict) -> None:
        self._f.write(json.dumps(_json_safe(record), separators=(",", ":")) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


def read_log(path: Path, *, repair: bool = True) -> tuple[dict, list[dict], dict | None, list[str]]:
    """(header, step records, summary or None, notes). A last line cut short by a kill (no newline)
    was never a complete record: ``repair`` drops it from the file (before resuming), otherwise it
    is only skipped and noted (reading a stored run). Any other bad line is an error."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise LogError(f"cannot read the mission log: {e.strerror or e}", file=str(path)) from None
    notes = []
    lines = raw.split(b"\n")
    tail = lines.pop()                    # after the last newline: b"" if the file ends cleanly
    if tail and not repair:
        notes.append(f"the last line of {path.name} is incomplete (a write cut short) and is not shown")
    elif tail:
        # every record ends with a newline that is written and fsynced with it: a last line without
        # one was cut short by a kill, whatever it holds
        with open(path, "r+b") as f:
            f.truncate(len(raw) - len(tail))
            f.flush()
            os.fsync(f.fileno())
        notes.append(f"dropped an incomplete last line of {path} (a write cut short); the step is recomputed")
    records = []
    for n, line in enumerate(lines, start=1):
        try:
            rec = json.loads(line)
        except ValueError as e:
            raise LogError(f"line {n} is not JSON ({e.msg})", file=str(path), line=n,
                           hint="the log is append-only: restore it or start a new one") from None
        if not isinstance(rec, dict) or "kind" not in rec:
            raise LogError(f"line {n} is not a mission-log record", file=str(path), line=n)
        rec["_line"] = n
        records.append(rec)
    if not records or records[0]["kind"] != "header":
        raise LogError("the log has no header line", file=str(path), line=1,
                       hint="resume only logs written by `twinguard monitor`")
    header = records[0]
    if header.get("schema") != LOG_SCHEMA:
        raise LogError(f"unknown log schema {header.get('schema')!r}", file=str(path), line=1)
    steps = [r for r in records[1:] if r["kind"] == "step"]
    summaries = [r for r in records[1:] if r["kind"] == "summary"]
    for i, r in enumerate(steps):
        if r.get("t") != i:
            raise LogError(f"line {r['_line']}: step t={r.get('t')} where t={i} was expected", file=str(path),
                           line=r["_line"])
    return header, steps, (summaries[-1] if summaries else None), notes


def strip_volatile(obj):
    """A record without its wall-clock fields (for comparing runs)."""
    if isinstance(obj, dict):
        return {k: strip_volatile(v) for k, v in obj.items() if k not in VOLATILE and k != "_line"}
    if isinstance(obj, list):
        return [strip_volatile(v) for v in obj]
    return obj


# --------------------------------------------------------------------------------------------
# observation streams

class Stream:
    """One observed transition per line: {"action": A, "next": {variable: value, ...}} with an
    optional "state" (must be the mission's current state) and "t"."""

    KEYS = {"t", "state", "action", "next"}

    def __init__(self, source: str):
        self.name = "<stdin>" if source == "-" else source
        try:
            self._f = sys.stdin.buffer if source == "-" else open(source, "rb")
        except OSError as e:
            raise StreamError(f"cannot read the observations: {e.strerror or e}", file=source) from None
        self.line = 0

    def __iter__(self) -> Iterator[tuple[int, dict]]:
        for raw in self._f:
            self.line += 1
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as e:
                raise self.error(f"not UTF-8 text (byte {e.start + 1})") from None
            if not text.strip():
                continue
            try:
                obj = json.loads(text)
            except ValueError as e:
                raise self.error(f"not JSON ({e.msg} at column {e.colno})") from None
            if not isinstance(obj, dict):
                raise self.error("an observation is a JSON object {\"action\": ..., \"next\": {...}}")
            unknown = sorted(set(obj) - self.KEYS)
            if unknown:
                raise self.error(f"unknown key(s) {', '.join(unknown)}", hint="keys: action, next, state, t")
            for k in ("action", "next"):
                if k not in obj:
                    raise self.error(f"missing \"{k}\"")
            if not isinstance(obj["action"], str):
                raise self.error("\"action\" must be a string")
            for k in ("next", "state"):
                if k in obj and (not isinstance(obj[k], dict) or
                                 any(isinstance(v, bool) or not isinstance(v, int) for v in obj[k].values())):
                    raise self.error(f"\"{k}\" must map variable names to integers")
            yield self.line, obj

    def error(self, message: str, hint: str | None = None) -> StreamError:
        return StreamError(message, file=self.name, line=self.line, hint=hint)

    def close(self) -> None:
        if self._f is not sys.stdin.buffer:
            self._f.close()


def _match_state(mm: MissionModel, values: dict, candidates: set[int] | None, stream: Stream, what: str) -> int:
    unknown = sorted(set(values) - set(mm.variables))
    if unknown:
        raise stream.error(f"\"{what}\": {', '.join(unknown)} is not a variable of the model",
                           hint=f"variables: {', '.join(mm.variables)}")
    needed = [v for v in mm.variables if v != "pending"]
    missing = [v for v in needed if v not in values]
    if missing:
        raise stream.error(f"\"{what}\" lacks {', '.join(missing)}")
    idx = [mm.variables.index(v) for v in values]
    want = np.array([values[v] for v in values])
    pool = sorted(candidates) if candidates is not None else range(len(mm.table))
    hits = [s for s in pool if np.array_equal(mm.table[s, idx], want)]
    if not hits:
        return -1
    return hits[0]


# --------------------------------------------------------------------------------------------
# the mission

def estimates_of(posteriors: dict[str, risk.Beta], settings: dict) -> dict[str, float]:
    return {k: float(risk.estimate(d, settings["estimator"], alpha=settings["alpha"], epsilon=settings["epsilon"]))
            for k, d in posteriors.items()}


def priors_of(scenario: Scenario, parameters: list[str]) -> dict[str, risk.Beta]:
    return {p: risk.Beta(scenario.parameters[p].prior.alpha, scenario.parameters[p].prior.beta) for p in parameters}


def _rng(seed: int | None, t: int, stream: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed or 0), t, stream]))


SIM, DECIDE, SENSE = 0, 1, 2


class Mission:
    """One mission over a :class:`MissionModel`; :meth:`run` writes its log and returns the summary."""

    def __init__(self, mm: MissionModel, settings: dict, log_path: Path,
                 progress: Callable[[dict], None] | None = None, policy_maps: bool = False):
        self.mm, self.settings, self.log_path = mm, settings, Path(log_path)
        self.progress = progress
        self.notes: list[str] = []
        self.policy_maps = policy_maps      # write policy_t0.json / policy_final.json beside the log
        self.last_plan: tuple[int, Plan] | None = None

    def _policy_map(self, plan: Plan | None, name: str, t: int) -> None:
        if not self.policy_maps or plan is None:
            return
        scheduler.export_policy_map(plan.mdp, plan.analysis.scheduler, self.mm.built,
                                    self.log_path.parent / name, objective=f"min_cost at t={t}")

    # -- one record --
    def _plan_record(self, t: int, s: int, posteriors, observation: dict | None, cumulative: float,
                     timings: dict, twin_rec: dict | None = None) -> tuple[dict, Plan | None]:
        mm = self.mm
        status = mm.status(s)
        t0 = time.perf_counter()
        est = estimates_of(posteriors, self.settings)
        timings["estimate"] = time.perf_counter() - t0
        plan = None
        rec = {"kind": "step", "t": t, "time": now(), "state": mm.valuation(s), "status": status,
               "observation": observation, "posteriors": {k: d.as_dict() for k, d in posteriors.items()},
               "estimates": est, "cumulative_cost": cumulative}
        if twin_rec is not None:
            rec["twin"] = twin_rec
        if status == "flying" and t >= self.settings["steps"]:
            rec["status"] = status = "steps_exhausted"
        if status == "flying":
            plan = plan_at(mm, s, est, self.settings, _rng(self.settings["seed"], t, DECIDE))
            p = dict(plan.record["plan"])
            alert = p.pop("alert")
            rec["plan"] = p
            timings.update(plan.record["timings"])
            rec["decision"] = {"action": mm.action_names[plan.choice], "policy": p["policy"]}
            if plan.distribution and len(plan.distribution) > 1:
                rec["decision"]["distribution"] = plan.distribution
            rec["alert"] = alert
        else:
            rec.update(plan=None, decision=None, alert=None)
        rec["timings"] = timings
        return rec, plan

    def _observation(self, s: int, choice: int, s_next: int, planned: str | None) -> dict:
        mm = self.mm
        action = mm.action_names[choice]
        m = mm.manoeuvre_of(action)
        ys = mm.trials(s, s_next)
        crashed = bool(mm.crash[s_next])
        cost = float(m.cost) + (float(mm.scenario.failure_cost) if crashed else 0.0)
        obs = {"from": mm.valuation(s), "action": action, "to": mm.valuation(s_next),
               "parameter": m.parameter, "trials": ys, "cost": cost}
        if planned is not None and planned != action:
            obs["deviation"] = {"planned": planned}
        return obs

    # -- the loop --
    def run(self, *, resume: bool = False, header_extra: dict | None = None) -> dict:
        mm, st = self.mm, self.settings
        posteriors = priors_of(mm.scenario, mm.parameters)
        s, t, cumulative = mm.init, 0, 0.0
        decision: str | None = None
        first: dict | None = None
        alerts = 0
        logged_observations: list[dict] = []
        steps: list[dict] = []
        last: dict | None = None
        sensing = None
        if st["sensing"] == "strain":
            from .sensing import StrainTwin, cache_dir

            sensing = StrainTwin(mm.scenario, cache_dir())
            if self.policy_maps:        # a run folder of its own: keep the estimator's figures with it
                doc = {"sensor_key": sensing.sensor.key(), "sensor": sensing.sensor.as_dict(),
                       **sensing.confusion.as_dict()}
                (self.log_path.parent / "sensors.json").write_text(json.dumps(doc) + "\n", encoding="utf-8")
        s_phys = mm.init           # the physical asset's state (differs from s in its damage when sensing)
        if resume and self.log_path.exists() and b"\n" not in self.log_path.read_bytes():
            # killed while writing the header: nothing was logged yet
            self.log_path.write_bytes(b"")
            self.notes.append(f"{self.log_path} held only a cut-short header: starting the mission afresh")
        if resume and self.log_path.exists() and self.log_path.stat().st_size > 0:
            header, steps, summary, notes = read_log(self.log_path)
            self.notes += notes
            _check_header(header, mm, st, self.log_path)
            if summary is not None:
                return strip_internal(summary)
            try:
                self._check_chain(steps)
            except (KeyError, TypeError) as e:
                raise LogError(f"a step record lacks or mistypes a field ({e})", file=str(self.log_path),
                               hint="the log is not a complete twinguard mission log") from None
            for r in steps:            # replay: the posteriors follow from the observations alone
                obs = r["observation"]
                if obs is not None and sensing is not None:     # the filter follows the same estimates
                    est = r["twin"]["estimate"]
                    info = sensing.assimilate(obs["parameter"], risk.mean(posteriors[obs["parameter"]]),
                                              (est["z1"], est["z2"]))
                    if info["successes"] != obs["trials"] or info["weights"] != obs["trial_weights"]:
                        raise LogError(f"line {r['_line']}: the expected trials do not follow from the logged "
                                       f"estimates", file=str(self.log_path), line=r["_line"])
                if obs is not None:
                    posteriors = _update(posteriors, obs)
                    logged_observations.append(obs)
                if {k: d.as_dict() for k, d in posteriors.items()} != r["posteriors"]:
                    raise LogError(f"line {r['_line']}: the posteriors do not follow from the logged observations",
                                   file=str(self.log_path), line=r["_line"])
                alerts += r.get("alert") is not None
            last = steps[-1] if steps else None
            if last is not None:
                t = last["t"]
                s = mm.built.state_index(last["state"], what=f"{self.log_path}:{last['_line']} state")
                s_phys = s
                if sensing is not None:
                    s_phys = mm.built.state_index({**last["state"], **last["twin"]["truth"]},
                                                  what=f"{self.log_path}:{last['_line']} physical state")
                cumulative = last["cumulative_cost"]
                decision = last["decision"]["action"] if last.get("decision") else None
                first = steps[0]
            log = MissionLog(self.log_path)
        else:
            if resume:
                self.notes.append(f"{self.log_path} does not exist yet: starting the mission")
            elif self.log_path.exists() and self.log_path.stat().st_size > 0:
                raise UsageError(f"{self.log_path} already holds a mission log",
                                 hint="pass --resume to continue it, or choose another --log")
            log = MissionLog(self.log_path)
            log.write({"kind": "header", "schema": LOG_SCHEMA, "created": now(),
                       "scenario": {"name": mm.scenario.name, "path": mm.scenario.path,
                                    "sha256": _scenario_digest(mm.scenario)},
                       "settings": st, "model": mm.size, "variables": mm.variables,
                       "parameters": mm.parameters, "versions": {"twinguard": __version__, **storm.versions()},
                       "scenario_context": scheduler.scenario_context(mm.scenario),
                       "priors": {k: d.as_dict() for k, d in priors_of(mm.scenario, mm.parameters).items()},
                       **(header_extra or {})})
        def emit(rec: dict) -> None:
            nonlocal last, alerts
            log.write(rec)
            last = rec
            alerts += rec["alert"] is not None
            self._tell(rec)

        stream = None
        try:
            stream = Stream(st["observations"]) if st["source"] == "stream" else None
            feed = iter(stream) if stream else None
            if stream:
                for obs in logged_observations:          # lines already in the log are skipped
                    n, line = _next_line(feed, stream)
                    if line is None:
                        raise StreamError(f"the stream ends before the {len(logged_observations)} observations "
                                          f"already in the log", file=stream.name, line=stream.line)
                    if line["action"] != obs["action"] or any(obs["to"].get(k) != v for k, v in line["next"].items()):
                        raise StreamError("this observation differs from the one logged for it", file=stream.name,
                                          line=n, hint="resume with the same stream the log was written from")
            truth = mm.truth(st["true_q"]) if stream is None else None
            if not steps:       # t = 0: the plan under the prior
                twin0 = None
                if sensing is not None:
                    z = dict(zip(("z1", "z2"), mm.scenario.damage.initial))
                    # t = 0: the twin is calibrated, its digital state is the known initial damage
                    twin0 = {"truth": z, "estimate": dict(z), "filtered_mean": [float(v) for v in z.values()],
                             "filtered_map": dict(z)}
                rec, plan = self._plan_record(0, s, posteriors, None, 0.0, {}, twin0)
                emit(rec)
                first = rec
                decision = rec["decision"]["action"] if rec["decision"] else None
                self._policy_map(plan, "policy_t0.json", 0)
                self.last_plan = (0, plan)
            while decision is not None:
                t += 1
                timings = {}
                t0 = time.perf_counter()
                choice = mm.choices(s)[decision]
                twin_rec = None
                if sensing is not None:
                    s_phys, s_next, obs, twin_rec = self._sensed_step(sensing, s, s_phys, decision, truth,
                                                                      posteriors, t)
                elif stream is None:
                    s_next = mm.sample(truth, choice, _rng(st["seed"], t, SIM))
                    planned = None
                else:
                    n, line = _next_line(feed, stream)
                    if line is None:
                        self.notes.append(f"the stream ended after {t - 1} observations; resume with more")
                        return {"kind": "pending", "t": t - 1}
                    s_next, choice, planned = self._from_stream(s, decision, line, stream, t)
                if sensing is None:
                    obs = self._observation(s, choice, s_next, planned)
                timings["observe"] = time.perf_counter() - t0
                t0 = time.perf_counter()
                posteriors = _update(posteriors, obs)
                timings["update"] = time.perf_counter() - t0
                cumulative = cumulative + obs["cost"]
                rec, plan = self._plan_record(t, s_next, posteriors, obs, cumulative, timings, twin_rec)
                emit(rec)
                s = s_next
                decision = rec["decision"]["action"] if rec["decision"] else None
                if plan is not None:
                    self.last_plan = (t, plan)
            if stream is not None:
                extra = sum(1 for _ in feed)
                if extra:
                    self.notes.append(f"the mission ended at step {t}; {extra} more line(s) of {stream.name} "
                                      f"were not used")
            if self.last_plan is not None:
                self._policy_map(self.last_plan[1], "policy_final.json", self.last_plan[0])
            summary = _summary(mm, st, first, last, posteriors, alerts)
            log.write(summary)
            return summary
        finally:
            log.close()
            if stream:
                stream.close()

    def _check_chain(self, steps: list[dict]) -> None:
        """Each step must start where the previous one ended, and its cost add up."""
        for prev, r in zip(steps, steps[1:]):
            obs, where = r["observation"], f"line {r['_line']}"
            if obs is None:
                raise LogError(f"{where}: step t={r['t']} has no observation", file=str(self.log_path), line=r["_line"])
            if obs["from"] != prev["state"] or obs["to"] != r["state"]:
                raise LogError(f"{where}: the step does not continue from the previous state "
                               f"{_short(prev['state'])}", file=str(self.log_path), line=r["_line"])
            if abs(prev["cumulative_cost"] + obs["cost"] - r["cumulative_cost"]) > 1e-9 * max(1.0, r["cumulative_cost"]):
                raise LogError(f"{where}: cumulative_cost does not add up", file=str(self.log_path), line=r["_line"])

    def _sensed_step(self, sensing, s: int, s_phys: int, decision: str, truth, posteriors, t: int):
        """Fly the manoeuvre on the physical asset, sense its wing, estimate and filter the damage;
        the next planning state is the position with the filtered damage (its MAP)."""
        mm, st = self.mm, self.settings
        choice = mm.choices(s_phys)[decision]
        nxt_phys = mm.sample(truth, choice, _rng(st["seed"], t, SIM))
        i1, i2 = mm.z
        true_levels = (int(mm.table[nxt_phys, i1]), int(mm.table[nxt_phys, i2]))
        estimate = sensing.sense(true_levels, _rng(st["seed"], t, SENSE))
        m = mm.manoeuvre_of(decision)
        info = sensing.assimilate(m.parameter, risk.mean(posteriors[m.parameter]), estimate)
        if mm.status(nxt_phys) == "flying":
            s_next = mm.built.state_index({**mm.valuation(nxt_phys), "z1": info["map"][0], "z2": info["map"][1]},
                                          what="the filtered state")
        else:
            s_next = nxt_phys          # the mission is over: goal or crash is what physically happened
        crashed = bool(mm.crash[nxt_phys])
        obs = {"from": mm.valuation(s), "action": decision, "to": mm.valuation(s_next), "parameter": m.parameter,
               "trials": info["successes"], "trial_weights": info["weights"],
               "cost": float(m.cost) + (float(mm.scenario.failure_cost) if crashed else 0.0)}
        twin_rec = {"truth": {"z1": true_levels[0], "z2": true_levels[1]},
                    "estimate": {"z1": estimate[0], "z2": estimate[1]},
                    "filtered_mean": info["mean"], "filtered_map": {"z1": info["map"][0], "z2": info["map"][1]}}
        return nxt_phys, s_next, obs, twin_rec

    def _from_stream(self, s: int, decision: str, line: dict, stream: Stream, t: int) -> tuple[int, int, str | None]:
        mm = self.mm
        if "t" in line and line["t"] != t:
            raise stream.error(f"\"t\": {line['t']} but this observation is step {t}",
                               hint="one line per step, in order; t is optional")
        if "state" in line:
            at = _match_state(mm, line["state"], {s}, stream, "state")
            if at < 0:
                raise stream.error(f"the transition starts at {line['state']} but the mission is at {mm.valuation(s)}")
        choices = mm.choices(s)
        action = line["action"]
        if action not in choices:
            raise stream.error(f"action {action!r} is not possible at {mm.valuation(s)}",
                               hint=f"possible: {', '.join(sorted(choices))}")
        choice = choices[action]
        outcomes = mm.outcomes(choice)
        nxt = _match_state(mm, line["next"], outcomes, stream, "next")
        if nxt < 0:
            shown = "; ".join(_short(mm.valuation(o)) for o in sorted(outcomes)[:6])
            raise stream.error(f"{_short(line['next'])} is not a possible outcome of {action} from {_short(mm.valuation(s))}",
                               hint=f"possible: {shown}")
        return nxt, choice, (decision if decision != action else None)

    def _tell(self, rec: dict) -> None:
        if self.progress:
            self.progress(rec)


def strip_internal(rec: dict) -> dict:
    return {k: v for k, v in rec.items() if k != "_line"}


def _short(v: dict) -> str:
    return ",".join(f"{k}={x}" for k, x in v.items())


def _next_line(feed, stream):
    try:
        return next(feed)
    except StopIteration:
        return None, None


def _update(posteriors: dict[str, risk.Beta], obs: dict) -> dict[str, risk.Beta]:
    """The conjugate update of one step's trials, one at a time (panel 1 first)."""
    out = dict(posteriors)
    p = obs["parameter"]
    weights = obs.get("trial_weights")
    for i, y in enumerate(obs["trials"]):
        out[p] = out[p].update_many(y, weights[i]) if weights is not None else out[p].update(y)
    return out


def _cost_value(rec: dict) -> float | None:
    plan = rec.get("plan")
    if not plan:
        return None
    v = plan["expected_cost_to_go"]["value"]
    return float(v) if not isinstance(v, str) else float(v)


def _check_header(header: dict, mm: MissionModel, settings: dict, path: Path) -> None:
    digest = _scenario_digest(mm.scenario)
    if header["scenario"]["sha256"] != digest:
        raise LogError(f"the log was written for another version of {header['scenario']['path']} "
                       f"(scenario file changed)", file=str(path), line=1,
                       hint="resume with the scenario the log was started with")
    logged = header["settings"]
    diff = [k for k in sorted(set(logged) | set(settings)) if logged.get(k) != settings.get(k)]
    if diff:
        shown = "; ".join(f"{k}: log {logged.get(k)!r} vs now {settings.get(k)!r}" for k in diff)
        raise LogError(f"the options differ from the log's: {shown}", file=str(path), line=1,
                       hint="resume with the same options, or leave them out to use the log's")


def _reduction(expected: float | None, actual: float) -> float | None:
    if expected and math.isfinite(expected) and expected > 0:
        return 100.0 * (expected - actual) / expected
    return None


def _summary(mm: MissionModel, st: dict, first: dict, final: dict,
             posteriors: dict[str, risk.Beta], alerts: int) -> dict:
    initial_cost = _cost_value(first)
    actual = float(final["cumulative_cost"])
    finished = final["status"] in ("goal", "crash")
    # a mission cut short by the step limit has not paid its whole cost: no reduction to state
    reduction = _reduction(initial_cost, actual) if finished else None
    # The expected cost prices a crash at the failure cost; every mission ends in goal or crash, so
    # its failure part is failure_cost * (1 - safety) of the flown policy, the rest is manoeuvres.
    fc = float(mm.scenario.failure_cost)
    split = None
    if finished and first.get("plan") and initial_cost is not None and math.isfinite(initial_cost):
        failure_part = fc * (1.0 - float(first["plan"]["safety"]["value"]))
        crashed = final["status"] == "crash"
        actual_manoeuvres = actual - (fc if crashed else 0.0)
        split = {"expected_failure_cost": failure_part, "expected_manoeuvre_cost": initial_cost - failure_part,
                 "actual_manoeuvre_cost": actual_manoeuvres,
                 "manoeuvre_cost_reduction_percent": _reduction(initial_cost - failure_part, actual_manoeuvres)}
    post = {}
    for k, d in posteriors.items():
        entry = {**d.as_dict(), "mean": risk.mean(d), "map": risk.map_estimate(d),
                 "estimate": final["estimates"][k]}
        if st.get("true_q"):
            entry["true"] = st["true_q"][k]
            entry["error"] = risk.mean(d) - st["true_q"][k]
        post[k] = entry
    return {"kind": "summary", "time": now(), "steps": final["t"], "outcome": final["status"],
            "initial_expected_cost": initial_cost, "actual_cost": actual, "cost_reduction_percent": reduction,
            "initial_cost_split": split, "alerts": alerts, "final_state": final["state"], "posteriors": post}


def settings_from_log(path: Path) -> dict:
    """The settings a log was written with (to resume without repeating the options)."""
    header, _, _, _ = read_log(path)
    return header["settings"]


def merge_resume_settings(logged: dict, opts: MonitorOptions, given: set[str]) -> MonitorOptions:
    """Options not given on the command line come from the log."""
    out = MonitorOptions(**{**opts.__dict__})
    for k in ("estimator", "alpha", "epsilon", "threshold", "mode", "steps", "seed", "sensing", "precision"):
        if k not in given and k in logged:
            setattr(out, k, logged[k])
    if "observations" not in given and logged.get("source") == "stream":
        out.observations = logged.get("observations")
    if "true_q" not in given and logged.get("true_q"):
        out.true_q = dict(logged["true_q"])
    return out


# --------------------------------------------------------------------------------------------
# campaigns: many seeded missions over one built model

def _mean_ci(xs: list[float], lower: float | None = None) -> dict:
    """Mean and t-interval; ``lower`` clips the interval at a bound the quantity cannot cross."""
    from scipy import stats

    a = np.asarray([x for x in xs if x is not None], dtype=float)
    n = len(a)
    if n == 0:
        return {"n": 0, "mean": None, "ci95": None, "sd": None}
    m = float(a.mean())
    if n == 1:
        return {"n": 1, "mean": m, "ci95": None, "sd": None}
    sd = float(a.std(ddof=1))
    h = float(stats.t.ppf(0.975, n - 1) * sd / math.sqrt(n))
    lo = m - h if lower is None else max(lower, m - h)
    return {"n": n, "mean": m, "ci95": [lo, m + h], "sd": sd}


def _wilson(k: int, n: int) -> dict:
    if n == 0:
        return {"k": 0, "n": 0, "rate": None, "ci95": None}
    z = 1.959963984540054
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return {"k": k, "n": n, "rate": p, "ci95": [max(0.0, centre - half), min(1.0, centre + half)]}


def campaign(mm: MissionModel, settings: dict, runs: int, seed0: int, out_dir: Path,
             progress: Callable[[int, dict], None] | None = None) -> dict:
    """``runs`` missions with seeds seed0, seed0 + 1, ...; each keeps its own log in ``out_dir``."""
    if runs < 1:
        raise UsageError(f"--runs must be at least 1, got {runs}")
    out_dir = Path(out_dir)
    summaries = []
    for i in range(runs):
        seed = seed0 + i
        st = {**settings, "seed": seed}
        mission = Mission(mm, st, out_dir / f"mission-seed{seed}.jsonl")
        summ = mission.run(resume=True)
        summaries.append({"seed": seed, **{k: v for k, v in summ.items() if k not in ("kind", "time")}})
        if progress:
            progress(i + 1, summaries[-1])
    n = len(summaries)
    outcomes = [s["outcome"] for s in summaries]
    errors = {}
    for p in mm.parameters:
        errs = [s["posteriors"][p].get("error") for s in summaries]
        errors[p] = {"signed": _mean_ci(errs), "absolute": _mean_ci([abs(e) for e in errs if e is not None], lower=0.0),
                     "true": settings["true_q"][p] if settings.get("true_q") else None}
    return {
        "kind": "campaign", "scenario": mm.scenario.name, "runs": n, "seeds": [seed0, seed0 + n - 1],
        "settings": {k: v for k, v in settings.items() if k != "seed"},
        "initial_expected_cost": _mean_ci([s["initial_expected_cost"] for s in summaries]),
        "actual_cost": _mean_ci([s["actual_cost"] for s in summaries]),
        # missions cut short by the step limit state no reduction and are left out of its mean
        "cost_reduction_percent": _mean_ci([s["cost_reduction_percent"] for s in summaries]),
        "expected_failure_cost": _mean_ci([(s.get("initial_cost_split") or {}).get("expected_failure_cost")
                                           for s in summaries]),
        "manoeuvre_cost_reduction_percent": _mean_ci([(s.get("initial_cost_split") or {}).get(
            "manoeuvre_cost_reduction_percent") for s in summaries]),
        "steps": _mean_ci([float(s["steps"]) for s in summaries]),
        "goal_rate": _wilson(outcomes.count("goal"), n),
        "crash_rate": _wilson(outcomes.count("crash"), n),
        "runs_with_alerts": sum(1 for s in summaries if s["alerts"]),
        "posterior_error": errors,
        "missions": summaries,
    }
