"""The mission's model, built once for any number of missions: the parametric MDP, its checker,
and everything a mission step needs indexed by state (structure, actions, labels, sub-steps)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from generator import Scenario, write_model
from verifier import storm
from verifier.core import contract
from verifier.core.errors import UsageError
from verifier.core.options import DEFAULT_MAX_STATES
from verifier.planning import Checker, Spec


class MissionModel:
    """Render + parse + build once; the states, actions and outcomes of the mission MDP."""

    def __init__(self, scenario: Scenario, work_dir: Path, precision: float = 1e-6,
                 max_states: int = DEFAULT_MAX_STATES, *, force: bool = False):
        scenario.check_size(max_states)
        t0 = time.perf_counter()
        prism, _ = write_model(scenario, work_dir, force=force)
        self.render_seconds = time.perf_counter() - t0
        self.scenario = scenario
        self.built: storm.BuiltModel = storm.build(prism, stochastic_by_construction=True)
        self.spec = Spec()
        self.checker = Checker(self.built.program, self.spec, precision)
        self.precision = precision
        self.parameters = list(self.built.parameters)
        self.table = self.built.state_table()
        self.variables = self.built.variables
        mid = self.built.instantiate({p: 0.5 for p in self.parameters})
        self.structure = storm.export_arrays(mid, labels=(contract.GOAL, contract.CRASH, contract.DONE))
        # a graph property, the same at every estimate strictly inside (0, 1) and from every state
        self.stopping = self.checker.stops(mid)
        ex = self.structure
        self.groups = ex.groups
        self.action_names = [ex.action_of(c) or f"choice{c}" for c in range(ex.matrix.shape[0])]
        self.goal = ex.labels[contract.GOAL]
        self.crash = ex.labels[contract.CRASH]
        self.done = ex.labels[contract.DONE] | self.goal | self.crash
        wear = np.array([a == contract.WEAR for a in self.action_names])
        all_wear = np.logical_and.reduceat(wear, self.groups[:-1]) & (np.diff(self.groups) > 0)
        self.intermediate = all_wear & ~self.done       # inside a step: the panel-2 sub-step
        self.manoeuvres = {m.name: m for m in scenario.manoeuvres}
        self.actions = scenario.actions()               # action -> its manoeuvre, exactly
        self.z = tuple(self.variables.index(v) for v in contract.DAMAGE)
        self.fail_level = scenario.damage.failure_level
        self.init = int(self.built.model.initial_states[0])
        self.size = self.built.size
        self._truth: dict[tuple, storm.ModelArrays] = {}
        self._engine = None

    @property
    def engine(self):
        """The planning engine (verifier.planning.engine) of this model, built on first use."""
        if self._engine is None:
            from verifier.planning.engine import Engine

            self._engine = Engine(self.built, self.checker, stopping=self.stopping)
        return self._engine

    # -- states and actions --
    def valuation(self, s: int) -> dict[str, int]:
        return self.built.valuation_of(s)

    def choices(self, s: int) -> dict[str, int]:
        """action name -> global choice index at state s."""
        return {self.action_names[c]: c for c in range(self.groups[s], self.groups[s + 1])}

    def manoeuvre_of(self, action: str):
        """The manoeuvre an action flies (the generator's exact action table, no name guessing)."""
        entry = self.actions.get(action)
        if entry is None:
            raise UsageError(f"action {action!r} is not a manoeuvre of the scenario",
                             hint=f"manoeuvres: {', '.join(self.manoeuvres)}")
        return self.manoeuvres[entry["manoeuvre"]]

    def status(self, s: int) -> str:
        return "goal" if self.goal[s] else ("crash" if self.crash[s] else ("done" if self.done[s] else "flying"))

    # -- dynamics --
    def truth(self, true_q: dict[str, float]) -> storm.ModelArrays:
        """The physical asset: the model at the true q, numbered like the parametric model."""
        key = tuple(sorted(true_q.items()))
        if key not in self._truth:
            mdp = self.built.instantiate(true_q, keep_structure=True)
            self._truth[key] = storm.export_arrays(mdp)
        return self._truth[key]

    def sample(self, truth: storm.ModelArrays, choice: int, rng: np.random.Generator) -> int:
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
