"""The independent reference evaluation of a scheduler: the Markov chain its policy induces on the
model at one parameter point, solved without Storm's solvers.

The model's explicit structure comes from the Storm layer's build (:mod:`.models`): that much of
Storm is trusted, as it is by every check of the chain. From there everything is done here: the
states the policy reaches from the start (a scheduler that does not cover one is refused, naming
it and how it was reached), the induced chain with exact rational probabilities (the doubles of
Storm's build read exactly, each choice's normalised to sum to exactly one, mixed by the policy's
exact distribution), its graph analysis and its solve (:mod:`.chain`: exact rational elimination, or a
scipy solve with a rigorous error bound).

The result's bounds enclose the exact value of that chain: P[!crash U goal] (a goal state counts
as safe even if it is also a crash) and the expected cost until done (goal or crash without a
``"done"`` label; infinite if done is not reached almost surely). That chain has the model's
probabilities as the doubles of Storm's build, which differ from exact ones by rounding (1e-16
relative each) that the bounds do not cover; graph facts (a safety of exactly 0 or 1, an infinite
cost) are exact. A state that is goal or crash and done needs no decision; a state with one choice
takes it."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.errors import UsageError

from . import chain
from .models import Explicit, ModelSource, ReferenceModel, choice_names, reference_model
from .policies import Key, Policy, SchedulerLike, as_policy


@dataclass(frozen=True)
class Reference:
    """A scheduler's safety and expected cost from one state at one parameter point, each with
    bounds that enclose the exact value of its induced chain; ``*_exact`` is that value when the
    exact solver ran (None for the float solver or an infinite cost)."""

    safety: Bounds
    cost: Bounds
    params: dict[str, float]
    start: dict[str, int]
    scheduler: str
    chain_states: int
    method: str  # "exact" (rational elimination) or "float" (scipy, residual bound)
    safety_exact: Fraction | None = None
    cost_exact: Fraction | None = None

    @property
    def where(self) -> str:
        """``from (x=0, y=0) at q_gen=0.1, q_agg=0.2``: the state and point, as messages say them."""
        state = "(" + ", ".join(f"{k}={v}" for k, v in self.start.items()) + ")"
        at = f" at {show_point(self.params)}" if self.params else ""
        return f"from {state}{at}"


def show_point(q: Mapping[str, float]) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in q.items()) or "(no parameters)"


@dataclass
class _Chain:
    rows: list[dict[int, Fraction]]
    reward: list[Fraction]
    goal: set[int]
    crash: set[int]
    finish: set[int]  # where the cost stops


def _induced(model: ReferenceModel, policy: Policy, ex: Explicit, start: int, q: dict[str, float]) -> _Chain:
    """The chain the policy induces from ``start``: the states it reaches, renumbered in the order
    found (``start`` is 0)."""
    a, spec = ex.arrays, model.spec
    goal, crash = a.labels[spec.goal], a.labels[spec.crash]
    finish = a.labels[spec.done] if spec.done else goal | crash
    free = (goal | crash) & finish
    reward = a.rewards[spec.reward]
    M = a.matrix
    order, pos = [start], {start: 0}
    came: dict[int, tuple[int, str]] = {}  # state -> (predecessor, action), for the messages
    rows: list[dict[int, Fraction]] = []
    rewards: list[Fraction] = []
    i = 0
    while i < len(order):
        s = order[i]
        i += 1
        if free[s]:
            rows.append({})
            rewards.append(Fraction(0))
            continue
        key: Key = tuple(int(v) for v in ex.table[s])
        names = choice_names(a, s)
        dist = policy.decide(key) if len(names) > 1 else {names[0]: Fraction(1)}
        if dist is None:
            raise UsageError(_uncovered(model, policy, ex, s, came, q))
        row: dict[int, Fraction] = {}
        r = Fraction(0)
        lo = int(a.groups[s])
        for act, p in dist.items():
            if act not in names:
                raise UsageError(
                    f"{policy.name} takes action {act!r} in state {model.show(key)}, which {model.name} "
                    f"does not offer there",
                    hint=f"actions there: {', '.join(names)}",
                )
            c = lo + names.index(act)
            r += p * Fraction(float(reward[c]))
            lo_c, hi_c = M.indptr[c], M.indptr[c + 1]
            branch = {int(t): Fraction(float(v)) for t, v in zip(M.indices[lo_c:hi_c], M.data[lo_c:hi_c]) if v != 0}
            total = sum(branch.values(), Fraction(0))  # 1 within rounding: normalised to exactly 1
            for t, v in branch.items():
                if t not in pos:
                    pos[t] = len(order)
                    order.append(t)
                    came[t] = (s, act)
                j = pos[t]
                row[j] = row.get(j, Fraction(0)) + (p * v if total == 1 else p * v / total)
        rows.append(row)
        rewards.append(r)
    members = np.array(order)

    def subset(mask: np.ndarray) -> set[int]:
        return {j for j, s in enumerate(members) if mask[s]}

    return _Chain(rows, rewards, subset(goal), subset(crash), subset(finish))


def _uncovered(
    model: ReferenceModel, policy: Policy, ex: Explicit, s: int, came: dict[int, tuple[int, str]], q: dict[str, float]
) -> str:
    key = tuple(int(v) for v in ex.table[s])
    path: list[str] = []
    t = s
    while t in came and len(path) < 5:
        t, act = came[t]
        path.append(f"{act} from {model.show(tuple(int(v) for v in ex.table[t]))}")
    via = f", reached by {'; '.join(path)}{'; ...' if t in came else ''}" if path else ""
    at = f" at {show_point(q)}" if q else ""
    what = f"which its policy reaches{at}{via}" if path else "where its evaluation starts"
    return (
        f"{policy.name} does not cover the state {model.show(key)}, {what}: "
        f"give it an action there (the model offers {', '.join(choice_names(ex.arrays, s))})"
    )


def reference_evaluation(
    model: ModelSource | ReferenceModel,
    scheduler: SchedulerLike,
    params: Mapping[str, float] | None = None,
    *,
    from_state: Mapping[str, int] | None = None,
    method: str = "auto",
) -> Reference:
    """The scheduler's safety P[!crash U goal] and expected cost from ``from_state`` (default: the
    state a scheduler file was computed from, else the model's initial state) on the model at
    ``params``, computed independently of Storm's solvers (module docstring). ``method``: "exact",
    "float" or "auto" (:mod:`.chain`)."""
    m = reference_model(model)
    policy = as_policy(scheduler, m)
    q = m.point(params)
    ex = m.at(q)
    if from_state is None and policy.start is not None:
        from_state = dict(zip(m.variables, policy.start))
    start = m.state(ex, from_state)
    c = _induced(m, policy, ex, start, q)
    safety = chain.reach_probability(c.rows, c.goal, c.crash, 0, method=method)
    cost = chain.expected_reward(c.rows, c.reward, c.finish, 0, method=method)
    return Reference(
        safety=safety.bounds,
        cost=cost.bounds,
        params=q,
        start={v: int(x) for v, x in zip(m.variables, ex.table[start])},
        scheduler=policy.name,
        chain_states=len(c.rows),
        method="exact" if {safety.method, cost.method} <= {"exact", "graph analysis"} else "float",
        safety_exact=safety.exact,
        cost_exact=cost.exact,
    )
