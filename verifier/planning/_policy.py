"""Memoryless (possibly randomised) policies on an instantiated MDP held as arrays: evaluation by
sparse solves, occupation measures, mixing, and the policy's induced chain as a Storm DTMC."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from twinguard.verifier import storm
from twinguard.verifier.core.graph import reachable_from

from . import solve
from .spec import Spec


@dataclass
class Policy:
    """A memoryless (possibly randomised) policy: one probability per choice of the arrays."""

    probs: np.ndarray
    safety: float
    cost: float
    deterministic: bool
    source: str

    def point(self) -> dict:
        return {"cost": self.cost, "safety": self.safety}


def is_deterministic(probs: np.ndarray) -> bool:
    """Does a policy (one probability per choice) take one choice at every state?"""
    return bool(np.all((probs == 0.0) | (probs == 1.0)))


class PolicyModel:
    """An instantiated MDP as arrays and what the constrained solver and its certificates compute on
    it. Goal and crash states count as stopped (the until property and the cost both end there):
    they carry no occupation and no cost, whatever transitions the MDP gives them."""

    def __init__(self, mdp, spec: Spec, to_original: np.ndarray | None = None):
        self.to_original = to_original  # state of ``mdp`` -> state of the model the caller holds
        self.arrays = storm.export_arrays(mdp, rewards=(spec.reward,), labels=spec.labels)
        a = self.arrays
        self.mdp = mdp
        self.spec = spec
        self.T = a.matrix
        self.groups = a.groups
        self.S = a.n_states
        self.R = self.T.shape[0]
        self.state_of = a.state_of_choice
        self.cost = a.rewards[spec.reward]
        self.goal = a.labels[spec.goal]
        self.crash = a.labels[spec.crash]
        self.done = a.labels[spec.done] if spec.done else None
        self.stop = self.goal | self.crash | (self.done if self.done is not None else False)
        self.init = int(np.flatnonzero(a.initial)[0])
        self.transient = ~self.stop

    def policy_matrix(self, probs: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
        Pi = sp.csr_matrix((probs, np.arange(self.R), self.groups), shape=(self.S, self.R))
        P = (Pi @ self.T).tocsr()
        r = Pi @ self.cost
        return P, r

    def evaluate(self, probs: np.ndarray) -> tuple[float, float]:
        """(safety, expected cost) of a memoryless policy, by sparse solves on the states it reaches
        from the initial one (a set closed under its successors: the values there are the whole
        chain's; at the paper's scale about a tenth of the states)."""
        P, r = self.policy_matrix(probs)
        keep = np.flatnonzero(reachable_from(P, self.init))
        P, r = P[keep][:, keep], r[keep]
        at = int(np.searchsorted(keep, self.init))
        goal, crash, stop = self.goal[keep], self.crash[keep], self.stop[keep]
        safety = solve.reach_probability(P, goal, crash)[at]
        r = np.where(stop, 0.0, r)
        cost = solve.expected_reward(P, r, stop)[at]
        return float(min(1.0, max(0.0, safety))), float(cost)

    def visits(self, probs: np.ndarray) -> np.ndarray:
        """Expected number of visits of each transient state (0 for stopped states, and for the
        states the policy never reaches from the initial one)."""
        P, _ = self.policy_matrix(probs)
        t = np.flatnonzero(self.transient & reachable_from(P, self.init))
        A = sp.identity(len(t), format="csc") - P[t][:, t].T.tocsc()
        b = (t == self.init).astype(float)
        x = np.zeros(self.S)
        if self.transient[self.init]:
            x[t] = spla.spsolve(A, b) if len(t) > 1 else b / A.toarray()[0, 0]
        return x

    def deterministic(self, choices: np.ndarray) -> np.ndarray:
        """Choice probabilities of a deterministic scheduler given by its local choice per state."""
        probs = np.zeros(self.R)
        probs[self.groups[:-1] + np.asarray(choices, dtype=np.int64)] = 1.0
        return probs

    def of_original(self, choices: np.ndarray) -> np.ndarray:
        """Local choices of a scheduler of the caller's model, read at this model's states."""
        return choices if self.to_original is None else np.asarray(choices)[self.to_original]

    def mix(self, a: np.ndarray, b: np.ndarray, lam: float, fallback: np.ndarray) -> np.ndarray:
        """The memoryless policy with the occupation measure lam * x_a + (1 - lam) * x_b."""
        xa, xb = self.visits(a), self.visits(b)
        return self.of_occupation(lam * xa[self.state_of] * a + (1 - lam) * xb[self.state_of] * b, fallback)

    def of_occupation(self, occupation: np.ndarray, fallback: np.ndarray, floor: float = 0.0) -> np.ndarray:
        """The memoryless policy of an occupation measure (one value per choice): each state's
        choices in proportion to their occupation, and ``fallback``'s distribution at every state
        whose occupation is at most ``floor`` (the states the measure never visits, goal and crash
        among them): a policy has a distribution at every state, what its scheduler file lists."""
        total = np.add.reduceat(occupation, self.groups[:-1]) if self.R else np.zeros(self.S)
        visited = (total > floor)[self.state_of]
        probs = np.where(visited, occupation / np.where(visited, total[self.state_of], 1.0), 0.0)
        return np.where(visited, probs, fallback)

    def storm_dtmc(self, probs: np.ndarray):
        """The policy's induced DTMC as a Storm model (labels and cost reward kept)."""
        P, r = self.policy_matrix(probs)
        return storm.dtmc_from_matrix(P, r, self.spec.reward, labels_from=self.mdp)
