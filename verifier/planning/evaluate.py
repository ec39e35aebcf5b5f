"""A stored scheduler evaluated under other parameters: ``twinguard evaluate``.

The scheduler file (``scheduler*.json`` of verify, ``twinguard.scheduler/1``) names each state it
reaches by its variable values and gives an action, or a distribution {action: probability}. It is
matched against the model (the run folder's NAME.prism, or a given file) by valuation; every state
the policy reaches from the start (the model's initial state, or ``--from-state``) must be in the
file, else the file does not match the model (the first such state is named). States the policy
never reaches take their first choice (no number depends on them). The start defaults to the
file's own ``initial_state`` (where verify computed it from), else the model's initial state.

* At a point q: the policy's induced chain of the MDP instantiated at q is a Storm DTMC, checked by
  Storm's sound value iteration (safety and expected cost with sound bounds).
* Over a box B: the robust value iteration on the affine arrays, once against the policy (nature
  minimises safety, maximises cost) and once for it, gives sound lower and upper bounds of the
  value over the whole box; for a deterministic scheduler Storm's parameter lifting on its
  parametric chain proves them again (the reported bound is then Storm's). Storm's values at the
  box's corners are attained in B: ``value`` is the worst corner (least safety, largest cost), so
  lower <= value <= upper, and the verdict (if a threshold is given) holds only if the proven lower
  bound of safety over B reaches p, is violated if a corner is proven below p.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order

from twinguard.verifier import storm
from twinguard.verifier.core import schemas
from twinguard.verifier.core.bounds import Bounds, verdict_of
from twinguard.verifier.core.errors import CertificateError, UsageError
from twinguard.verifier.core.jsonread import loads, not_json
from twinguard.verifier.core.tolerances import at_least, at_most

from ._robust_box import Box, parse_box
from ._robust_vi import RobustArrays
from .affine import AffineModel, NotAffine
from .checker import Checker
from .robust import lifted_bounds
from .spec import Spec

SCHEMA = schemas.EVALUATION
SUM_TOLERANCE = 1e-6  # a randomised state's probabilities must sum to 1 within this
UNLABELLED = ""  # a file's null action: the state's one unlabelled command


@dataclass
class StoredScheduler:
    """A scheduler file read: its variables (without ``action``) and valuation -> {action: prob}."""

    path: str
    kind: str
    objective: str | None
    variables: list[str]
    table: dict  # tuple of ints -> {action: probability}
    initial: tuple | None

    @property
    def randomised(self) -> bool:
        return any(len(d) > 1 for d in self.table.values())


def _bad(path, field: str, message: str, hint: str | None = None) -> UsageError:
    return UsageError(f"{path}: {field}: {message}", hint=hint)


def read_scheduler(path: str | Path) -> StoredScheduler:
    """Read and check a scheduler file (errors name the file and the field)."""
    path = str(path)
    try:
        doc = loads(Path(path).read_text())
    except RecursionError:
        raise UsageError(f"{path}: the JSON is nested too deeply") from None
    except OSError as e:
        raise UsageError(f"{path}: cannot read the scheduler file ({e.strerror or e})") from None
    except ValueError as e:
        raise UsageError(f"{path}: line {getattr(e, 'lineno', '?')}: {not_json(e)}") from None
    return scheduler_of(doc, path)


def scheduler_of(doc: object, path: str) -> StoredScheduler:
    """Check a scheduler document (``twinguard.scheduler/1``); ``path``: the name its errors give."""
    if not isinstance(doc, dict) or doc.get("schema") != schemas.SCHEDULER:
        got = doc.get("schema") if isinstance(doc, dict) else type(doc).__name__
        raise _bad(
            path,
            "schema",
            f"expected {schemas.SCHEDULER!r}, got {got!r}",
            hint="give a scheduler*.json that twinguard verify wrote",
        )
    variables = doc.get("variables")
    if not (
        isinstance(variables, list)
        and variables
        and variables[-1] == "action"
        and all(isinstance(v, str) for v in variables)
    ):
        raise _bad(path, "variables", "must be a list of variable names ending in \"action\"")
    names = variables[:-1]
    states = doc.get("states")
    if not isinstance(states, list):
        raise _bad(path, "states", "must be a list of rows")
    table = {}
    for i, row in enumerate(states):
        where = f"states[{i}]"
        if not isinstance(row, list) or len(row) != len(variables):
            raise _bad(path, where, f"must be a row of {len(variables)} values ({', '.join(variables)})")
        key = []
        for v, x in zip(names, row[:-1]):
            if isinstance(x, bool):
                x = int(x)
            if not isinstance(x, int):
                raise _bad(path, f"{where}.{v}", f"{x!r} is not an integer or boolean")
            key.append(x)
        act = row[-1]
        if act is None:  # verify writes null for an unlabelled command: the state's one such choice
            dist = {UNLABELLED: 1.0}
        elif isinstance(act, str):
            dist = {act: 1.0}
        elif isinstance(act, dict) and act and all(isinstance(k, str) for k in act):
            dist = {}
            for k, p in act.items():
                if isinstance(p, bool) or not isinstance(p, (int, float)) or not math.isfinite(p) or not 0 <= p <= 1:
                    raise _bad(path, f"{where}.action.{k}", f"{p!r} is not a probability")
                if p > 0:
                    dist[k] = float(p)
            if abs(sum(dist.values()) - 1.0) > SUM_TOLERANCE:
                raise _bad(path, f"{where}.action", f"the probabilities sum to {sum(dist.values())!r}, not 1")
        else:
            raise _bad(path, f"{where}.action", f"{act!r} is neither an action name nor {{action: probability}}")
        if tuple(key) in table:
            raise _bad(path, where, "this state is listed twice")
        table[tuple(key)] = dist
    init = doc.get("initial_state")
    initial = None
    if isinstance(init, int) and not isinstance(init, bool) and 0 <= init < len(states):
        initial = tuple(int(x) for x in states[init][:-1])
    return StoredScheduler(
        path=path,
        kind=str(doc.get("kind", "")),
        objective=doc.get("objective"),
        variables=names,
        table=table,
        initial=initial,
    )


ROBUST_PLAN = "the robust plan of the run (report.json: robust)"  # why a scheduler was picked
VERDICT_SCHEDULER = "the scheduler the run's verdict is about (report.json: scheduler)"


def verdict_reason(report: dict) -> str:
    """Why :func:`verdict_scheduler` picks the scheduler it names."""
    return ROBUST_PLAN if isinstance(report.get("robust"), dict) else VERDICT_SCHEDULER


def verdict_scheduler(report: dict) -> str | None:
    """The file name of the scheduler a verify report's verdict is about: the robust plan's for a
    robust run, else the reported scheduler's (None: the report names none)."""
    if isinstance(report.get("robust"), dict):
        return "scheduler_robust.json"
    info = report.get("scheduler")
    return Path(info["path"]).name if isinstance(info, dict) and isinstance(info.get("path"), str) else None


def pick_scheduler(run_dir: Path) -> tuple[Path, str]:
    """The scheduler of a run folder the verdict is about, and why it was picked."""
    report = run_dir / "report.json"
    r = None
    if report.is_file():
        try:
            r = loads(report.read_text())
        except ValueError:
            r = None
    return verdict_scheduler_file(r if isinstance(r, dict) else None, run_dir)


def verdict_scheduler_file(report: dict | None, run_dir: Path) -> tuple[Path, str]:
    """The scheduler file of ``run_dir`` that the verify ``report`` (report.json's contents, or
    None) has its verdict about, and why it was picked."""
    found = sorted(run_dir.glob("scheduler*.json"))
    if not found:
        raise UsageError(
            f"{run_dir}: no scheduler*.json in this folder",
            hint="give a folder that twinguard verify wrote, or a scheduler file",
        )
    if report is not None:
        if isinstance(report.get("robust"), dict) and (run_dir / "scheduler_robust.json").is_file():
            return run_dir / "scheduler_robust.json", ROBUST_PLAN
        name = verdict_scheduler({k: v for k, v in report.items() if k != "robust"})
        if name and (run_dir / name).is_file():
            return run_dir / name, VERDICT_SCHEDULER
    if len(found) == 1:
        return found[0], "the only scheduler*.json of the folder"
    raise UsageError(
        f"{run_dir}: several schedulers ({', '.join(p.name for p in found)}) and no report.json naming one",
        hint="give the scheduler file itself",
    )


def find_model(folder: Path) -> Path:
    """The run folder's NAME.prism (report.json names it; else the only .prism file)."""
    report = folder / "report.json"
    if report.is_file():
        try:
            prism = loads(report.read_text()).get("model", {}).get("prism")
        except (ValueError, AttributeError):
            prism = None
        if isinstance(prism, str) and (folder / Path(prism).name).is_file():
            return folder / Path(prism).name
    found = sorted(folder.glob("*.prism"))
    if len(found) != 1:
        raise UsageError(
            f"{folder}: {'no' if not found else 'more than one'} .prism model next to the scheduler",
            hint="name the model with --model FILE.prism",
        )
    return found[0]


def run_estimates(folder: Path) -> dict[str, float] | None:
    """The parameter values the run was verified at (report.json: estimates), or None."""
    report = folder / "report.json"
    if not report.is_file():
        return None
    try:
        est = loads(report.read_text()).get("estimates")
        return {k: float(v["value"]) for k, v in est.items()}
    except (AttributeError, KeyError, TypeError, ValueError):
        return None


class Matcher:
    """The stored scheduler on one numbering of the model: a probability per choice."""

    def __init__(self, stored: StoredScheduler, variables: list[str]):
        if sorted(stored.variables) != sorted(variables):
            raise _bad(
                stored.path,
                "variables",
                f"{', '.join(stored.variables)} do not match the model's {', '.join(variables)}",
                hint="give the model the scheduler was computed for (--model)",
            )
        self.stored = stored
        self.order = [stored.variables.index(v) for v in variables]  # model column -> file position
        self.variables = variables

    def key(self, row) -> tuple:
        """A model state's valuation (``variables`` order) in the file's order of variables."""
        out = [0] * len(self.order)
        for col, pos in enumerate(self.order):
            out[pos] = int(row[col])
        return tuple(out)

    def show(self, row) -> str:
        return ", ".join(f"{v}={int(x)}" for v, x in zip(self.variables, row))

    def probs(
        self,
        table: np.ndarray,
        arrays,
        done: np.ndarray,
        start: int,
        fallback: np.ndarray | None = None,
        *,
        single: bool = False,
    ) -> np.ndarray:
        """One probability per choice of ``arrays`` (a model whose state valuations are ``table``);
        ``fallback``: the global row of each state the policy never reaches (default: its first);
        ``single``: a state with one choice need not be in the file (a policy map lists decisions)."""
        groups, S = arrays.groups, arrays.n_states
        probs = np.zeros(len(arrays.state_of_choice))
        covered = np.zeros(S, bool)
        keys = [tuple(r) for r in np.asarray(table)[:, np.argsort(self.order)].tolist()]  # in the file's order
        for s in range(S):
            dist = self.stored.table.get(keys[s])
            if dist is None:
                continue
            lo, hi = int(groups[s]), int(groups[s + 1])
            names = [arrays.action_of(c) or f"choice{c - lo}" for c in range(lo, hi)]
            for act, p in dist.items():
                unlabelled = [c for c in range(lo, hi) if arrays.action_of(c) is None]
                if act == UNLABELLED and len(unlabelled) == 1:
                    probs[unlabelled[0]] += p
                elif act in names:
                    probs[lo + names.index(act)] += p
                elif act.startswith("choice") and act[6:].isdigit() and int(act[6:]) < hi - lo:
                    probs[lo + int(act[6:])] += p
                else:
                    raise UsageError(
                        f"{self.stored.path}: the state ({self.show(table[s])}) takes action {act!r}, "
                        f"which the model does not offer there",
                        hint=f"actions there: {', '.join(names)}; give the matching model (--model)",
                    )
            covered[s] = True
        free = ~covered & (done | (single & (np.diff(groups) == 1)))  # goal/crash: any choice will do
        probs[groups[:-1][free & (np.diff(groups) > 0)]] = 1.0
        T = arrays.matrix
        Pi = sp.csr_matrix((probs, np.arange(len(probs)), groups), shape=(S, len(probs)))
        reach = breadth_first_order((Pi @ T).tocsr(), int(start), directed=True, return_predecessors=False)
        missing = reach[~(covered | free)[reach]]
        if missing.size:
            s = int(np.sort(missing)[0])
            raise UsageError(
                f"{self.stored.path}: the scheduler does not cover the state ({self.show(table[s])}), "
                f"which it reaches from the start ({missing.size} such states)",
                hint="the file belongs to another model or another start (--model, --from-state)",
            )
        rest = ~(covered | free) & (np.diff(groups) > 0)
        probs[(groups[:-1] if fallback is None else fallback)[rest]] = 1.0  # never reached: any choice
        return probs


def default_spec(program) -> Spec:
    """The template contract's labels and reward (without ``done`` where the model has no such label)."""
    spec = Spec()
    return spec if not spec.done or program.has_label(spec.done) else spec.without_done()


class Evaluator:
    """The parametric model built once; the stored scheduler evaluated at points and over boxes."""

    def __init__(
        self,
        prism: Path,
        stored: StoredScheduler,
        *,
        constants: dict | None = None,
        from_state: dict | None = None,
        precision: float = 1e-6,
    ):
        self.prism, self.stored, self.precision = Path(prism), stored, precision
        self.built = storm.build(prism, constants or {})
        self.spec = default_spec(self.built.program)
        self.checker = Checker(self.built.program, self.spec, precision)
        self.matcher = Matcher(stored, self.built.variables)
        if from_state:
            start = self.built.state_index(from_state, what="--from-state")
        elif stored.initial is not None:  # where the scheduler was computed from (verify --from-state)
            start = self.built.state_index(
                dict(zip(stored.variables, stored.initial)), what=f"{stored.path}: initial_state"
            )
        else:
            start = storm.initial_state(self.built.model, what="evaluating a scheduler from the model's start")
        self.start_row = self.built.state_table()[start]
        self.start_valuation = self.built.valuation_of(start)

    @property
    def parameters(self) -> list[str]:
        return list(self.built.parameters)

    def _check_point(self, q: dict[str, float]) -> dict[str, float]:
        missing = [p for p in self.parameters if p not in q]
        extra = [p for p in q if p not in self.parameters]
        if extra:
            raise UsageError(
                f"{', '.join(extra)} is not a parameter of {self.prism.name}",
                hint=f"parameters: {', '.join(self.parameters) or 'none'}",
            )
        if missing:
            raise UsageError(
                f"give every parameter a value; missing: {', '.join(missing)}",
                hint="--q-gen/--q-agg/--param NAME=Q, or --region",
            )
        return {p: float(q[p]) for p in self.parameters}

    def _index(self, table: np.ndarray) -> int:
        hit = np.flatnonzero((table == self.start_row).all(axis=1))
        if not hit.size:
            raise UsageError(f"the start ({self.matcher.show(self.start_row)}) is not a state of the model there")
        return int(hit[0])

    def chain(self, q: dict[str, float]) -> tuple[storm.Model, storm.Model]:
        """(the policy's induced chain of the MDP instantiated at q, a Storm DTMC from the start with
        the labels and the cost reward -- 0 from goal and crash on --, that MDP)."""
        q = self._check_point(q)
        mdp = self.built.instantiate(q) if self.parameters else self.built.model
        table = storm.state_values(mdp, self.built.program, self.built.variables)
        arrays = storm.export_arrays(mdp, rewards=(self.spec.reward,), labels=self.spec.labels)
        done = arrays.labels[self.spec.goal] | arrays.labels[self.spec.crash]
        if self.spec.done:
            done = done | arrays.labels[self.spec.done]
        start = self._index(table)
        probs = self.matcher.probs(table, arrays, done, start)
        storm.with_initial_state(mdp, start)
        Pi = sp.csr_matrix((probs, np.arange(len(probs)), arrays.groups), shape=(arrays.n_states, len(probs)))
        P = (Pi @ arrays.matrix).tocsr()
        reward = np.where(done, 0.0, Pi @ arrays.rewards[self.spec.reward])
        return storm.dtmc_from_matrix(P, reward, self.spec.reward, labels_from=mdp), mdp

    def at(self, q: dict[str, float]) -> dict:
        """Storm's sound safety and expected cost of the policy's induced chain of the MDP at q."""
        q = self._check_point(q)
        dtmc, mdp = self.chain(q)
        stopping = self.checker.stops(mdp)
        return {
            "q": q,
            "safety": self.checker.safety(dtmc, dtmc=True, stopping=stopping),
            "cost": self.checker.value(dtmc, "dtmc_cost"),
            "stopping": stopping,
        }

    def over(self, box: Box) -> dict:
        """Sound bounds of the policy's safety and cost over the whole box (module docstring)."""
        if not self.parameters:
            raise UsageError(f"{self.prism.name} has no parameters: there is no region to evaluate over")
        try:
            am = AffineModel.of(self.built, self.spec)
        except NotAffine as e:
            raise UsageError(
                f"evaluation over a region needs every probability affine in one parameter: {e}",
                hint="evaluate at points instead (--param NAME=Q)",
            ) from None
        mid = {n: 0.5 * (lo + hi) for n, (lo, hi) in box.parameters.items()}
        mdp = self.built.instantiate(mid, keep_structure=True, valuations=False)
        arrays = storm.export_arrays(mdp, rewards=(self.spec.reward,), labels=self.spec.labels)
        start = self._index(self.built.state_table())
        # the states the policy never reaches follow Storm's min-cost scheduler at the box's middle:
        # their values count for nothing, and the value iteration settles fast on them
        template = self.checker.scheduler(mdp, "min_cost")
        fallback = am.groups[:-1] + storm.scheduler_choices(template, am.n_states)
        probs = self.matcher.probs(self.built.state_table(), arrays, am.done, start, fallback)
        storm.with_initial_state(mdp, start)
        if not self.checker.stops(mdp):
            raise UsageError(
                "evaluation over a region needs a model where every scheduler ends in goal or crash "
                "almost surely (the robust value iteration's upper bounds rely on it)",
                hint="evaluate at points instead (--param NAME=Q)",
            )
        ra = RobustArrays(am, box)
        vi = {
            (obj, against): ra.solve(obj, precision=self.precision, policy=probs, against=against).at(start)
            for obj in ("safety", "cost")
            for against in (True, False)
        }
        corners = [self.at(c) for c in box.corners()]
        s_lo, c_hi = vi["safety", True].lower, vi["cost", True].upper
        s_hi, c_lo = vi["safety", False].upper, vi["cost", False].lower
        engine = "robust value iteration against and for the policy (twinguard)"
        lifting = None
        deterministic = bool(np.all((probs == 0) | (probs == 1)))
        if deterministic:
            choices = np.flatnonzero(probs == 1) - am.groups[:-1]
            worst = lifted_bounds(
                self.built,
                self.checker,
                template,
                choices,
                box,
                start,
                bounds={"safety": vi["safety", True], "cost": vi["cost", True]},
                stopping=True,
                precision=self.precision,
                against=True,
            )
            best = lifted_bounds(
                self.built,
                self.checker,
                template,
                choices,
                box,
                start,
                bounds={"safety": vi["safety", False], "cost": vi["cost", False]},
                stopping=True,
                precision=self.precision,
                against=False,
            )
            lifting = {
                "worst_case": {"safety": worst["safety"], "cost": worst["cost"]},
                "best_case": {"safety": best["safety"], "cost": best["cost"]},
                "chain_states": worst["chain_states"],
            }
            s_lo = s_lo if worst["safety"] is None else worst["safety"]
            c_hi = c_hi if worst["cost"] is None else worst["cost"]
            s_hi = s_hi if best["safety"] is None else best["safety"]
            c_lo = c_lo if best["cost"] is None else best["cost"]
            engine = "Storm's parameter lifting on the scheduler's parametric chain (robust value iteration first)"
        ws = min(corners, key=lambda k: k["safety"].value)["safety"]
        wc = max(corners, key=lambda k: k["cost"].value)["cost"]
        lowest = min(k["safety"].value for k in corners)
        highest = max(k["safety"].value for k in corners)
        if not (at_most(s_lo, lowest) and at_least(s_hi, highest)):
            raise CertificateError(
                f"the bounds over the box [{s_lo!r}, {s_hi!r}] contradict Storm's safety at a "
                f"corner ({lowest!r} .. {highest!r})"
            )
        return {
            "safety": Bounds(ws.value, min(s_lo, ws.lower), max(s_hi, ws.upper)),
            "cost": Bounds(wc.value, min(c_lo, wc.lower), max(c_hi, wc.upper)),
            "worst_corner_safety": ws,
            "engine": engine,
            "lifting": lifting,
            "value_iteration": {f"{o}_{'against' if a else 'for'}_policy": b.as_dict() for (o, a), b in vi.items()},
            "corners": [{"q": k["q"], "safety": k["safety"].as_dict(), "cost": k["cost"].as_dict()} for k in corners],
        }


def evaluate_stored(
    prism: Path,
    stored: StoredScheduler,
    *,
    point: dict | None = None,
    region: str | None = None,
    from_state: dict | None = None,
    constants: dict | None = None,
    threshold: float | None = None,
    precision: float = 1e-6,
) -> dict:
    """The document ``twinguard evaluate --json`` prints (module docstring)."""
    ev = Evaluator(prism, stored, constants=constants, from_state=from_state, precision=precision)
    doc: dict[str, Any] = {
        "schema": SCHEMA,
        "scheduler": {
            "path": stored.path,
            "kind": stored.kind,
            "objective": stored.objective,
            "randomised": stored.randomised,
            "states": len(stored.table),
        },
        "model": str(prism),
        "from_state": ev.start_valuation,
    }
    if region is not None:
        box = parse_box(region, ev.parameters, ranges=ev.built.ranges)
        r = ev.over(box)
        doc["region"] = box.as_dict()
        safety, cost = r["safety"], r["cost"]
        doc.update(engine=r["engine"], lifting=r["lifting"], value_iteration=r["value_iteration"], corners=r["corners"])
        decide = Bounds(safety.value, safety.lower, r["worst_corner_safety"].upper)
    else:
        r = ev.at(point or {})
        doc["point"] = r["q"]
        safety, cost = r["safety"], r["cost"]
        doc["engine"] = "Storm's sound value iteration on the induced chain of the instantiated MDP"
        decide = safety
    doc["safety"], doc["cost"] = safety.as_dict(), cost.as_dict()
    if threshold is not None:
        doc["threshold"] = threshold
        doc["verdict"] = verdict_of(decide, threshold)
    return doc
