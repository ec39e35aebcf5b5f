"""A policy's Markov chain as an explanation sees it: the states the policy reaches from the start,
goal and crash states absorbing (P[!crash U goal] is decided there), each state named by its
valuation, and the *path graph* whose paths are (state, action) sequences -- a randomised state
gets one node per action it may take, so every path of the graph names the action of each step.

Transition probabilities are the model's doubles; the probability of a path is recomputed here
exactly, as the product of those doubles in rational arithmetic (:meth:`PolicyChain.exact`)."""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order

from twinguard.verifier.storm import ModelArrays


@dataclass
class Step:
    """One step of a path: the chain state, the global choice row taken, the action's name and the
    policy's probability of it (1 for a deterministic state)."""

    state: int
    choice: int
    action: str
    action_probability: float


@dataclass
class PolicyChain:
    order: np.ndarray  # chain state -> model state; order[0] is the start
    P: sp.csr_matrix  # the chain (n x n); goal and crash states absorbing
    goal: np.ndarray  # bool[n]
    crash: np.ndarray  # bool[n]: crash and not goal (goal wins, as in Storm and PRISM)
    table: np.ndarray  # int64[n, variables]: every chain state's valuation
    variables: list[str]
    booleans: set[str]
    arrays: ModelArrays  # the model's arrays (global choice rows)
    probs: np.ndarray  # the policy: a probability per global choice row
    graph: sp.csr_matrix  # the path graph: nodes 0..n-1 the chain states, then one per (state, action)
    node_choice: np.ndarray  # int64[nodes]: the choice a node stands for (-1: a state's own node)
    node_state: np.ndarray  # int64[nodes]: the chain state of a node
    single: np.ndarray  # int64[n]: the one choice of a state the policy does not randomise at (-1 else)

    @property
    def n(self) -> int:
        return len(self.order)

    @property
    def randomised(self) -> bool:
        return bool(np.any((self.single < 0) & ~(self.goal | self.crash)))

    def valuation(self, i: int) -> dict:
        """The chain state's variable values (booleans as true/false)."""
        return {v: (bool(x) if v in self.booleans else int(x)) for v, x in zip(self.variables, self.table[i])}

    def action_name(self, choice: int) -> str:
        s = int(np.searchsorted(self.arrays.groups, choice, side="right") - 1)
        return self.arrays.action_of(choice) or f"choice{choice - int(self.arrays.groups[s])}"

    def steps(self, nodes: list[int]) -> tuple[list[Step], int]:
        """A path of the path graph as its steps and the chain state it ends in."""
        out, k = [], 0
        while k < len(nodes) - 1:
            i = int(nodes[k])
            if self.single[i] >= 0:
                c, k = int(self.single[i]), k + 1
            else:
                c, k = int(self.node_choice[nodes[k + 1]]), k + 2
            out.append(Step(i, c, self.action_name(c), float(self.probs[c])))
        return out, int(nodes[-1])

    def exact(self, steps: list[Step], end: int) -> Fraction:
        """The path's probability: the product of its transitions' probabilities (and of the
        policy's action probabilities where it randomises), exactly, from the model's doubles."""
        T, order = self.arrays.matrix, self.order
        p = Fraction(1)
        targets = [s.state for s in steps[1:]] + [end]
        for step, nxt in zip(steps, targets):
            lo, hi = T.indptr[step.choice], T.indptr[step.choice + 1]
            cols, vals = T.indices[lo:hi], T.data[lo:hi]
            p *= sum((Fraction(float(v)) for c, v in zip(cols, vals) if c == order[nxt]), Fraction(0))
            if self.single[step.state] < 0:
                p *= Fraction(float(self.probs[step.choice]))
        return p

    def crash_steps(self, states: np.ndarray) -> list[Fraction]:
        """For each chain state, the exact probability that its next step enters a crash state."""
        T, groups = self.arrays.matrix, self.arrays.groups
        crash = np.zeros(T.shape[1], dtype=bool)
        crash[self.order[self.crash]] = True
        out = []
        for i in np.asarray(states).tolist():
            s, total = int(self.order[i]), Fraction(0)
            for c in range(int(groups[s]), int(groups[s + 1])):
                if self.probs[c] <= 0:
                    continue
                lo, hi = T.indptr[c], T.indptr[c + 1]
                into = sum(
                    (Fraction(float(v)) for col, v in zip(T.indices[lo:hi], T.data[lo:hi]) if crash[col]), Fraction(0)
                )
                total += into if self.single[i] >= 0 else into * Fraction(float(self.probs[c]))
            out.append(total)
        return out


def policy_chain(
    arrays: ModelArrays,
    probs: np.ndarray,
    start: int,
    goal: np.ndarray,
    crash: np.ndarray,
    table: np.ndarray,
    variables: list[str],
    booleans: set[str],
) -> PolicyChain:
    """The chain of the policy ``probs`` (a probability per choice row of ``arrays``) from ``start``
    (``goal``/``crash``: bool per model state; ``table``: the model's valuations)."""
    groups, T, S = arrays.groups, arrays.matrix, arrays.n_states
    probs = np.asarray(probs, dtype=np.float64)
    ends = goal | crash
    live = probs * np.repeat(~ends, np.diff(groups))  # the absorbing states take no choice
    Pi = sp.csr_matrix((live, np.arange(len(probs)), groups), shape=(S, len(probs)))
    P = (Pi @ T).tocsr() + sp.csr_matrix(
        (np.ones(int(ends.sum())), (np.flatnonzero(ends), np.flatnonzero(ends))), shape=(S, S)
    )
    P.eliminate_zeros()
    reach = breadth_first_order(P, int(start), directed=True, return_predecessors=False)
    order = np.concatenate([[start], np.sort(reach[reach != start])]).astype(np.int64)
    chain = P[order][:, order].tocsr()
    chain.sort_indices()
    n = len(order)
    g, c = goal[order], crash[order] & ~goal[order]
    pos = np.full(S, -1, dtype=np.int64)
    pos[order] = np.arange(n)
    owner = arrays.state_of_choice
    chosen = np.flatnonzero((live > 0) & (pos[owner] >= 0))  # the rows the policy takes in the chain
    at = pos[owner[chosen]]  # their chain states
    count = np.bincount(at, minlength=n)
    single = np.full(n, -1, dtype=np.int64)
    one = count[at] == 1
    single[at[one]] = chosen[one]
    extra = chosen[~one]  # a node of its own for each action of a randomising state
    source = np.where(one, at, 0)
    source[~one] = n + np.arange(extra.size)
    sub = T[chosen].tocoo()
    keep = sub.data > 0
    ends_at = np.flatnonzero(ends[order])
    rows = np.concatenate([source[sub.row[keep]], at[~one], ends_at])
    cols = np.concatenate([pos[sub.col[keep]], n + np.arange(extra.size), ends_at])
    vals = np.concatenate([sub.data[keep], probs[extra], np.ones(ends_at.size)])
    nodes = n + extra.size
    graph = sp.csr_matrix((vals, (rows, cols)), shape=(nodes, nodes))  # two updates into one state: summed
    node_choice = np.concatenate([np.full(n, -1, dtype=np.int64), extra.astype(np.int64)])
    node_state = np.concatenate([np.arange(n), at[~one]]).astype(np.int64)
    return PolicyChain(
        order=order,
        P=chain,
        goal=g,
        crash=c,
        table=np.asarray(table)[order],
        variables=list(variables),
        booleans=set(booleans),
        arrays=arrays,
        probs=probs,
        graph=graph,
        node_choice=node_choice,
        node_state=node_state,
        single=single,
    )
