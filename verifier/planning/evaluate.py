"""A stored scheduler evaluated under other parameters: ``twinguard evaluate``.

The scheduler file (read by :mod:`.stored`) is matched against the model (the run folder's
NAME.prism, or a given file) by valuation; every state the policy reaches from the start (the
model's initial state, or ``--from-state``) must be in the file, else the file does not match the
model (the first such state is named). States the policy never reaches take their first choice (no
number depends on them). The start defaults to the file's own ``initial_state`` (where verify
computed it from), else the model's initial state.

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

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order

from twinguard.verifier import storm
from twinguard.verifier.core import schemas
from twinguard.verifier.core.bounds import Bounds, verdict_of
from twinguard.verifier.core.errors import CertificateError, UsageError
from twinguard.verifier.core.tolerances import at_least, at_most

from ._robust_box import Box, parse_box
from ._robust_vi import RobustArrays
from .affine import AffineModel, NotAffine
from .checker import Checker
from .robust import lifted_bounds
from .spec import Spec
from .stored import UNLABELLED, StoredScheduler, field_error

SCHEMA = schemas.EVALUATION


class Matcher:
    """The stored scheduler on one numbering of the model: a probability per choice."""

    def __init__(self, stored: StoredScheduler, variables: list[str]):
        if sorted(stored.variables) != sorted(variables):
            raise field_error(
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


def _silent(message: str) -> None:
    pass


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
        progress: Callable[[str], None] | None = None,
        detail: Callable[[str], None] | None = None,
        spec: Spec | None = None,
    ):
        self.prism, self.stored, self.precision = Path(prism), stored, precision
        self.say = progress or _silent  # each stage of the work
        self.detail = detail or _silent  # what a stage found (verbose)
        self.say(f"building the model {self.prism.name}")
        self.built = storm.build(prism, constants or {})
        self.spec = spec or default_spec(self.built.program)  # ``spec``: a twin's labels and reward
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
        self.say("the policy on the model's arrays at the box's middle")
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
        vi = {}
        for obj in ("safety", "cost"):
            for against in (True, False):
                side = "against" if against else "for"
                self.say(f"robust value iteration over the box: {obj}, nature {side} the policy")
                vi[obj, against] = ra.solve(obj, precision=self.precision, policy=probs, against=against).at(start)
                b = vi[obj, against]
                self.detail(f"{obj} {side} the policy in [{b.lower!r}, {b.upper!r}]")
        corners = []
        points = list(box.corners())
        for i, c in enumerate(points, 1):
            self.say(f"corner {i}/{len(points)}: " + ", ".join(f"{n}={v:g}" for n, v in c.items()))
            corners.append(self.at(c))
            k = corners[-1]
            self.detail(f"corner {i}/{len(points)}: safety {k['safety'].value!r}, cost {k['cost'].value!r}")
        s_lo, c_hi = vi["safety", True].lower, vi["cost", True].upper
        s_hi, c_lo = vi["safety", False].upper, vi["cost", False].lower
        engine = "robust value iteration against and for the policy (twinguard)"
        lifting = None
        deterministic = bool(np.all((probs == 0) | (probs == 1)))
        if deterministic:
            choices = np.flatnonzero(probs == 1) - am.groups[:-1]
            self.say("Storm's parameter lifting on the scheduler's parametric chain: the worst case")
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
            self.say("Storm's parameter lifting on the scheduler's parametric chain: the best case")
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
    progress: Callable[[str], None] | None = None,
    detail: Callable[[str], None] | None = None,
    spec: Spec | None = None,
) -> dict:
    """The document ``twinguard evaluate --json`` prints (module docstring); ``progress`` is told
    each stage (over a box: each value iteration, corner and lifting), ``detail`` what each found;
    ``spec``: the labels and reward (default: the template contract's)."""
    ev = Evaluator(
        prism,
        stored,
        constants=constants,
        from_state=from_state,
        precision=precision,
        progress=progress,
        detail=detail,
        spec=spec,
    )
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
        ev.say("the policy's induced chain at " + ", ".join(f"{n}={v:g}" for n, v in (point or {}).items()))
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
