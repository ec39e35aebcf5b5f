"""The mission's model, built once for any number of missions: the parametric MDP, its checker,
and everything a mission step needs indexed by state (structure, actions, labels, sub-steps, the
learning rule of :mod:`.steps`). The model is a scenario's rendered template or a twin's own
PRISM file (:class:`twinguard.generator.twin.Twin`); from the build on, both are the same."""

from __future__ import annotations

import hashlib
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from twinguard.generator import MissionSource, Scenario, write_model
from twinguard.generator.twin import Twin
from twinguard.verifier import storm
from twinguard.verifier.core import contract
from twinguard.verifier.core.errors import LimitError, UsageError
from twinguard.verifier.core.options import DEFAULT_MAX_STATES
from twinguard.verifier.planning import Checker, Spec

from .steps import StepRule, Trial

COMMAND = "cannot learn from the model"  # how the learning rule's refusals begin

if TYPE_CHECKING:
    from twinguard.generator._fields import DamageLaw
    from twinguard.generator.scenario import Manoeuvre
    from twinguard.verifier.planning.engine import Engine


class MissionModel:
    """Render (a scenario) + parse + build once; the states, actions and outcomes of the mission MDP."""

    def __init__(
        self,
        scenario: MissionSource,
        work_dir: Path,
        precision: float = 1e-6,
        max_states: int = DEFAULT_MAX_STATES,
        *,
        force: bool = False,
    ) -> None:
        scenario.check_size(max_states)
        t0 = time.perf_counter()
        # exactly one of the two: a twin's own PRISM file, or a scenario's rendered template
        self.twin: Twin | None = scenario if isinstance(scenario, Twin) else None
        self.template: Scenario | None = scenario if isinstance(scenario, Scenario) else None
        if self.twin is not None:
            prism = Path(self.twin.prism)
            self.built: storm.BuiltModel = storm.build(prism, dict(self.twin.all_constants))
            spec = Spec(goal=self.twin.goal, crash=self.twin.crash, reward=self.twin.reward, done=self.twin.done)
            if spec.done and not self.built.program.has_label(spec.done):
                spec = spec.without_done()
            substeps = tuple(self.twin.substeps)
            if self.built.size["states"] > max_states:
                raise LimitError(
                    f"the model has {self.built.size['states']:,} states, more than --max-states {max_states:,}",
                    file=str(prism),
                    hint="raise --max-states to fly it",
                )
        elif self.template is not None:
            prism, _ = write_model(self.template, work_dir, force=force)
            self.built = storm.build(prism, stochastic_by_construction=True)
            spec, substeps = Spec(), (contract.WEAR,)
        else:
            raise TypeError(f"a mission flies a Scenario or a Twin, not {type(scenario).__name__}")
        self.render_seconds = time.perf_counter() - t0
        self.prism = Path(prism)
        source = self.prism.read_bytes()
        self.model_sha256 = hashlib.sha256(source).hexdigest()
        if self.twin is not None:  # the run folder keeps the model it was flown on, as NAME.prism
            _keep_copy(source, Path(work_dir) / f"{self.twin.name}.prism", self.prism, force=force)
        self.scenario: MissionSource = scenario
        self.work_dir = Path(work_dir)
        self.spec = spec
        self.checker = Checker(self.built.program, self.spec, precision)  # refuses a missing label or reward
        self.precision = precision
        self.parameters = list(self.built.parameters)
        self.table = self.built.state_table()
        self.variables = self.built.variables
        # each class's damage law (state-invariant unless the scenario gives bands or growth), and
        # the cap of every growth law's scale: estimates above it are instantiated at the cap; a
        # twin's parameter is capped where its admissible range ends below 1 (1 - 3*q: at 1/3)
        template = self.template
        flown = template.manoeuvres if template is not None else ()
        self.manoeuvres: dict[str, Manoeuvre] = {m.name: m for m in flown}
        self.laws: dict[str, DamageLaw] = {m.parameter: template.law(m.parameter) for m in flown if template}
        if self.template is not None:
            self.caps = {
                law.name: law.scale_max
                for law in self.laws.values()
                if law.form == "growth" and law.name in self.built.parameters
            }
        else:
            self.caps = {n: hi for n in self.parameters if (hi := self.built.admissible(n)[1]) < 1.0}
        # a point strictly inside every parameter's admissible range (a growth law's scale below 1 / its factor)
        mid = self.built.instantiate(self.built.probe())
        labels = tuple(dict.fromkeys(spec.labels))
        self.structure = storm.export_arrays(mid, labels=labels)
        # a graph property, the same at every estimate strictly inside (0, 1) and from every state
        self.stopping = self.checker.stops(mid)
        ex = self.structure
        self.groups = ex.groups
        self.action_names = [ex.action_of(c) or f"choice{c}" for c in range(ex.matrix.shape[0])]
        self.goal = ex.labels[spec.goal]
        self.crash = ex.labels[spec.crash]
        self.done = (ex.labels[spec.done] if spec.done else np.zeros_like(self.goal)) | self.goal | self.crash
        # the learning rule, from the model itself (steps.py): the sub-step states (the UAV's
        # panel-2 sub-step), every step's trials, refused at once where a step cannot be learned from
        self.rule = StepRule(self.built, ex, self.done, substeps, command=COMMAND)
        self.intermediate = self.rule.intermediate
        if self.twin is not None and self.rule.stochastic:  # every instantiation in range is a distribution
            self.built.stochastic_by_construction = True
        # action -> its manoeuvre, exactly (a twin's actions are the model's own: no manoeuvres)
        self.actions = self.template.actions() if self.template is not None else {}
        self.z = tuple(self.variables.index(v) for v in contract.DAMAGE) if self.template is not None else ()
        self.fail_level = self.template.damage.failure_level if self.template is not None else None
        start = self.twin.start if self.twin is not None else None
        self.init = (
            self.built.state_index(dict(start), what="the mission's start (--from-state)")
            if start
            else storm.initial_state(self.built.model, what="a mission")
        )
        if self.twin is not None and self.intermediate[self.init]:
            raise UsageError(
                f"the mission cannot start at {self.valuation(self.init)}: nothing is decided there (a sub-step)",
                hint="start at a state with a decision",
            )
        self.size = self.built.size
        self._truth: dict[tuple, storm.ModelArrays | ForeignTruth] = {}
        self._engine: Engine | None = None

    @property
    def learning(self) -> dict[str, str]:
        """Per parameter, how the mission learns it (:meth:`StepRule.rules`); a scenario's
        ``trials = "per_step"`` and strain sensing count their own way (:mod:`.observe`)."""
        return self.rule.rules()

    @property
    def engine(self) -> Engine:
        """The planning engine (twinguard.verifier.planning.engine) of this model, built on first use."""
        if self._engine is None:
            from twinguard.verifier.planning.engine import Engine

            self._engine = Engine(self.built, self.checker, stopping=self.stopping)
        return self._engine

    # -- states and actions --
    def valuation(self, s: int) -> dict[str, int]:
        return self.built.valuation_of(s)

    def choices(self, s: int) -> dict[str, int]:
        """action name -> global choice index at state s."""
        return {self.action_names[c]: c for c in range(self.groups[s], self.groups[s + 1])}

    def manoeuvre_of(self, action: str) -> Manoeuvre:
        """The manoeuvre an action flies (the generator's exact action table, no name guessing)."""
        entry = self.actions.get(action)
        if entry is None:
            raise UsageError(
                f"action {action!r} is not a manoeuvre of the scenario",
                hint=f"manoeuvres: {', '.join(self.manoeuvres)}",
            )
        return self.manoeuvres[entry["manoeuvre"]]

    def status(self, s: int) -> str:
        return "goal" if self.goal[s] else ("crash" if self.crash[s] else ("done" if self.done[s] else "flying"))

    # -- dynamics --
    def truth(self, true_q: dict[str, float]) -> storm.ModelArrays | ForeignTruth:
        """The physical asset: the model at the true q, numbered like the parametric model -- or,
        when the scenario's asset has banded damage that its model does not (``true_bands``), that
        asset's own model at its true values (:class:`ForeignTruth`)."""
        foreign = self.template.truth_scenario() if self.template is not None else None
        if foreign is not None:
            key = ("foreign",) + tuple(sorted(true_q.items()))
            if key not in self._truth:
                self._truth[key] = ForeignTruth(self, foreign, true_q)
            return self._truth[key]
        for k, cap in self.caps.items():
            if float(true_q.get(k, 0.0)) > cap:
                raise UsageError(
                    f"the true {k} = {true_q[k]:g} gives a level a damage probability above its growth law's cap",
                    hint=f"{k} must be <= cap / max(growth) = {cap:g}",
                )
        key = tuple(sorted(true_q.items()))
        if key not in self._truth:
            mdp = self.built.instantiate(true_q, keep_structure=True)
            self._truth[key] = storm.export_arrays(mdp)
        return self._truth[key]

    def sample(self, truth: storm.ModelArrays | ForeignTruth, choice: int, rng: np.random.Generator) -> int:
        """Fly one manoeuvre on the simulated asset: its command, then the panel-2 sub-step."""
        if isinstance(truth, ForeignTruth):
            return truth.sample(self, choice, rng)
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
            for nxt in M.indices[M.indptr[row] : M.indptr[row + 1]]:
                nxt = int(nxt)
                if self.intermediate[nxt]:
                    stack.append(int(self.groups[nxt]))
                else:
                    out.add(nxt)
        return out

    def quiet_outcome(self, s: int, choice: int) -> int | None:
        """The state a manoeuvre from s ends in when it damages nothing (no success of any
        parameter: the likely outcome while damage is rare) and the mission goes on; None when
        there is no such outcome."""
        for nxt in sorted(self.outcomes(choice)):
            if self.status(nxt) == "flying" and not any(t.y for t in self.trials(choice, nxt)):
                return nxt
        return None

    def trials(self, choice: int, s_next: int) -> list[Trial]:
        """The Bernoulli trials of the step that flies ``choice`` and ends in ``s_next``, by the
        model's own learning rule (:mod:`.steps`): the UAV's panel 1, then panel 2 unless the step
        crashed before panel 2's sub-step; any model's factors, entry by entry."""
        return self.rule.trials(choice, s_next)


def _keep_copy(source: bytes, copy: Path, original: Path, *, force: bool) -> None:
    """``copy`` holds the model's bytes: written where it is missing, refused where it holds other
    bytes (unless ``force``), left alone where it is the model itself."""
    if copy.exists() and (copy.resolve() == original.resolve() or copy.read_bytes() == source):
        return
    if copy.exists() and not force:
        raise UsageError(
            f"{copy} holds another model than {original}",
            hint="fly into another folder, or pass --force to replace it",
        )
    from twinguard.verifier.core.files import write_bytes

    write_bytes(copy, source)


class ForeignTruth:
    """A simulated asset whose model differs from the planner's in its damage law only (the same
    variables and states, other probabilities): its own model built at its true values, and the
    map between the two models' states by valuation."""

    def __init__(self, mm: MissionModel, scenario: Scenario, true_q: dict[str, float]):
        values = {**{k: v for k, v in true_q.items()}, **scenario.true_values()}
        prism, _ = write_model(scenario, mm.work_dir / "truth", force=True)
        used = scenario.spec["context"]["parameters_used"]
        missing = [k for k in used if k not in values]
        if missing:
            raise UsageError(f"the simulation needs the true value of {', '.join(missing)}")
        built = storm.build(prism, {k: repr(float(values[k])) for k in used})
        if built.variables != mm.variables:
            raise UsageError("the simulated asset's model has other variables than the planner's")
        self.arrays = storm.export_arrays(built.model)
        own = {tuple(row): i for i, row in enumerate(built.state_table().tolist())}
        self.to_truth = np.array([own.get(tuple(row), -1) for row in mm.table.tolist()])
        self.from_truth = np.full(len(own), -1)
        self.from_truth[self.to_truth[self.to_truth >= 0]] = np.flatnonzero(self.to_truth >= 0)
        names = [self.arrays.action_of(c) for c in range(self.arrays.matrix.shape[0])]
        self.choice = {
            (s, names[c]): c
            for s in range(self.arrays.n_states)
            for c in range(self.arrays.groups[s], self.arrays.groups[s + 1])
        }

    def sample(self, mm: MissionModel, choice: int, rng: np.random.Generator) -> int:
        s = int(np.searchsorted(mm.groups, choice, side="right") - 1)
        ts = int(self.to_truth[s])
        row = self.choice[(ts, mm.action_names[choice])]
        M = self.arrays.matrix
        while True:
            lo, hi = M.indptr[row], M.indptr[row + 1]
            cum = np.cumsum(M.data[lo:hi])
            k = int(np.searchsorted(cum, rng.random() * cum[-1], side="right"))
            nxt = int(self.from_truth[int(M.indices[lo:hi][min(k, hi - lo - 1)])])
            if nxt < 0:
                raise UsageError("the simulated asset reached a state the planner's model does not have")
            if not mm.intermediate[nxt]:
                return nxt
            row = self.choice[(int(self.to_truth[nxt]), contract.WEAR)]
