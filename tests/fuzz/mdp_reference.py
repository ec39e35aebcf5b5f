"""Values of an explored MDP (tests/fuzz/mdp_program.py) computed here, without Storm: the
fuzz tests' independent check of the numbers twinguard reports for a PRISM file.

Unbounded properties: the graph analyses first (states of probability 0 or 1, states of infinite
expected reward), then policy iteration with exact linear solves (numpy), and the result is
accepted only when it is provably the optimum: the value of an actual memoryless scheduler that is
also a fixed point of the Bellman operator (the unique one, once the graph analyses fixed the
states where fixed points differ). Step-bounded and next-step properties by backward induction.
Anything the checks cannot vouch for raises :class:`NoReference`."""

from __future__ import annotations

import math

import numpy as np

from tests.fuzz.mdp_program import Explored, NoReference

RESIDUAL = 1e-11  # the largest Bellman residual of an accepted solution (relative)


def _succ(m: Explored):
    return [[succ for _, succ, _ in cs] for cs in m.choices]


def attractor(m: Explored, allowed: set[int], target: set[int], *, every: bool) -> set[int]:
    """States of ``allowed`` that reach ``target`` with positive probability (through ``allowed``
    states) under some scheduler (``every=False``) or under every scheduler (``every=True``)."""
    succs = _succ(m)
    reach = set(target)
    changed = True
    while changed:
        changed = False
        for s in allowed - reach:
            hits = [any(t in reach for t in succ) for succ in succs[s]]
            if all(hits) if every else any(hits):
                reach.add(s)
                changed = True
    return reach


def prob1_exists(m: Explored, allowed: set[int], target: set[int]) -> set[int]:
    """States from which some scheduler reaches ``target`` through ``allowed`` states almost surely."""
    succs = _succ(m)
    u = set(allowed) | set(target)
    while True:
        r = set(target)
        changed = True
        while changed:
            changed = False
            for s in u - r:
                if any(all(t in u for t in succ) and any(t in r for t in succ) for succ in succs[s]):
                    r.add(s)
                    changed = True
        if r == u:
            return u
        u = r


def prob1_all(m: Explored, allowed: set[int], target: set[int]) -> set[int]:
    """States from which every scheduler reaches ``target`` through ``allowed`` states almost surely."""
    everything = set(range(len(m.states)))
    zero_min = everything - attractor(m, allowed, target, every=True)  # some scheduler never reaches
    bad = attractor(m, allowed - set(target), zero_min, every=False)  # can get there with p > 0
    return everything - bad


def _solve(m: Explored, unknown: list[int], fixed: dict[int, float], reward: bool, opt, policy: dict[int, int]):
    """The value of ``policy`` on ``unknown`` states (others fixed): (I - P) x = b."""
    pos = {s: i for i, s in enumerate(unknown)}
    n = len(unknown)
    a = np.eye(n)
    b = np.zeros(n)
    for s in unknown:
        _, succ, r = m.choices[s][policy[s]]
        if reward:
            b[pos[s]] += float(r)
        for t, p in succ.items():
            if t in pos:
                a[pos[s], pos[t]] -= float(p)
            else:
                b[pos[s]] += float(p) * fixed[t]
    try:
        x = np.linalg.solve(a, b) if n else np.zeros(0)
    except np.linalg.LinAlgError:
        raise NoReference("a singular policy system") from None
    if not np.all(np.isfinite(x)):
        raise NoReference("a non-finite policy value")
    values = dict(fixed)
    values.update({s: float(x[pos[s]]) for s in unknown})
    return values


def _q(m: Explored, s: int, c: int, values: dict[int, float], reward: bool) -> float:
    _, succ, r = m.choices[s][c]
    return (float(r) if reward else 0.0) + sum(float(p) * values[t] for t, p in succ.items())


def optimise(
    m: Explored,
    unknown: set[int],
    fixed: dict[int, float],
    opt: str,
    start: dict[int, int],
    *,
    reward: bool = False,
    allowed=None,
) -> dict[int, float]:
    """Policy iteration from the proper scheduler ``start``; ``allowed(s)``: the choices a
    scheduler may take (default: all). Switches only on a strict improvement."""
    better = (lambda a, b: a > b) if opt == "max" else (lambda a, b: a < b)
    order = sorted(unknown)
    policy = dict(start)
    for _ in range(200):
        values = _solve(m, order, fixed, reward, opt, policy)
        changed = False
        for s in order:
            here = values[s]
            tol = 1e-12 * max(1.0, abs(here))
            best_c, best = policy[s], here
            for c in allowed(s) if allowed else range(len(m.choices[s])):
                q = _q(m, s, c, values, reward)
                if better(q, best + (tol if opt == "max" else -tol)):
                    best_c, best = c, q
            if best_c != policy[s]:
                policy[s] = best_c
                changed = True
        if not changed:
            break
    else:
        raise NoReference("policy iteration did not settle")
    for s in order:  # a fixed point of the Bellman operator?
        qs = [_q(m, s, c, values, reward) for c in (allowed(s) if allowed else range(len(m.choices[s])))]
        best = max(qs) if opt == "max" else min(qs)
        if abs(best - values[s]) > RESIDUAL * max(1.0, abs(values[s])):
            raise NoReference("no fixed point")
    return values


def _towards(m: Explored, states: set[int], goal: set[int], allowed=None) -> dict[int, int]:
    """A scheduler on ``states`` that moves towards ``goal`` (each state's choice has a successor
    nearer to it): proper wherever ``goal`` is reachable under every choice made."""
    policy, reached = {}, set(goal)
    frontier = True
    while frontier:
        frontier = False
        for s in sorted(states - reached):
            for c in allowed(s) if allowed else range(len(m.choices[s])):
                if any(t in reached for t in m.choices[s][c][1]):
                    policy[s] = c
                    reached.add(s)
                    frontier = True
                    break
    for s in states - set(policy):
        policy[s] = next(iter(allowed(s))) if allowed else 0
    return policy


def until(m: Explored, phi: set[int], psi: set[int], opt: str) -> list[float]:
    """P{opt}=? [phi U psi] at every state."""
    everything = set(range(len(m.states)))
    allowed = (phi | psi) if phi is not None else everything
    positive = attractor(m, allowed - psi, psi, every=(opt == "min"))
    fixed = {s: (1.0 if s in psi else 0.0) for s in everything - (positive - psi)}
    unknown = positive - psi
    if opt == "max":
        sure = prob1_exists(m, allowed - psi, psi)
    else:
        sure = prob1_all(m, allowed - psi, psi) & positive
    for s in sure:
        fixed[s] = 1.0
    unknown -= sure
    start = _towards(m, unknown, set(fixed) - {s for s, v in fixed.items() if v == 0.0})
    values = optimise(m, unknown, fixed, opt, start)
    return [values[s] for s in range(len(m.states))]


def bounded(m: Explored, phi: set[int] | None, psi: set[int], steps: int, opt: str) -> list[float]:
    """P{opt}=? [phi U<=steps psi] at every state (backward induction)."""
    n = len(m.states)
    pick = max if opt == "max" else min
    x = [1.0 if s in psi else 0.0 for s in range(n)]
    for _ in range(steps):
        x = [
            1.0
            if s in psi
            else 0.0
            if (phi is not None and s not in phi)
            else pick(sum(float(p) * x[t] for t, p in succ.items()) for _, succ, _ in m.choices[s])
            for s in range(n)
        ]
    return x


def next_step(m: Explored, psi: set[int], opt: str) -> list[float]:
    pick = max if opt == "max" else min
    return [pick(sum(float(p) for t, p in succ.items() if t in psi) for _, succ, _ in cs) for cs in m.choices]


def reach_reward(m: Explored, target: set[int], opt: str) -> list[float]:
    """R{opt}=? [F target] at every state: infinite where the optimising scheduler cannot (min) or
    some scheduler may not (max) reach the target almost surely; otherwise the expected reward
    collected before reaching it."""
    if any(r < 0 for cs in m.choices for _, _, r in cs):
        raise NoReference("negative rewards")
    everything = set(range(len(m.states)))
    finite = (prob1_exists if opt == "min" else prob1_all)(m, everything - target, target)
    fixed = {s: (0.0 if s in target else math.inf) for s in everything - (finite - target)}
    unknown = finite - target

    def allowed(s):
        return [c for c, (_, succ, _) in enumerate(m.choices[s]) if all(t in finite for t in succ)]

    start = _towards(m, unknown, target, allowed)
    # (the allowed choices never lead to a state of infinite reward: its value does not matter)
    values = optimise(m, unknown, {s: 0.0 for s in fixed}, opt, start, reward=True, allowed=allowed)
    return [fixed[s] if s in fixed else values[s] for s in range(len(m.states))]
