"""Explicit sparse matrices of a Storm model, in bulk (via Storm's UMB export), and exact-arithmetic
free re-computation of DTMC values with scipy -- the independent half of every certificate."""

from __future__ import annotations

import io
import os
import tarfile
import tempfile
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import stormpy

from . import storm


@dataclass
class Explicit:
    """A sparse model: row groups (state -> choices), the choice x state matrix, rewards, labels."""

    groups: np.ndarray           # int64[S+1]
    matrix: sp.csr_matrix        # choices x states
    rewards: dict                # name -> float64[choices] (state rewards folded in)
    labels: dict                 # name -> bool[S]
    initial: np.ndarray          # bool[S]
    action_names: list | None = None    # sorted action strings
    actions: np.ndarray | None = None   # uint32[choices]: index into action_names

    @property
    def state_of_choice(self) -> np.ndarray:
        return np.repeat(np.arange(self.n_states), np.diff(self.groups))

    def action_of(self, choice: int) -> str | None:
        return None if self.actions is None else self.action_names[int(self.actions[choice])]

    @property
    def n_states(self) -> int:
        return len(self.groups) - 1


def export(model, rewards: tuple[str, ...] = (), labels: tuple[str, ...] = ()) -> Explicit:
    opts = stormpy.io.UmbExportOptions()
    opts.compression = stormpy.io.CompressionMode.NO_COMPRESSION
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "model.umb")
        storm.run(stormpy.io.export_to_umb, model, path, options=opts, what="exporting the model")
        with open(path, "rb") as f:
            blob = f.read()
    with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
        names = set(tar.getnames())

        def arr(name, dtype):
            return np.frombuffer(tar.extractfile(name).read(), dtype=dtype)

        n_states = model.nr_states
        indptr = arr("choice-to-branches.bin", "<u8").astype(np.int64)
        n_choices = len(indptr) - 1
        if "state-to-choices.bin" in names:
            groups = arr("state-to-choices.bin", "<u8").astype(np.int64)
        else:
            groups = np.arange(n_states + 1, dtype=np.int64)
        cols = arr("branch-to-target.bin", "<u8").astype(np.int64)
        vals = arr("branch-to-probability.bin", "<f8").astype(np.float64)

        def bits(name):
            raw = arr(name, "<u8").view(np.uint8)
            return np.unpackbits(raw, bitorder="little")[:n_states].astype(bool)

        out_rewards = {}
        for r in rewards:
            total = np.zeros(n_choices)
            base = f"annotations/rewards/{r}"
            if f"{base}/choices/values.bin" in names:
                total += arr(f"{base}/choices/values.bin", "<f8")
            if f"{base}/states/values.bin" in names:
                total += np.repeat(arr(f"{base}/states/values.bin", "<f8"), np.diff(groups))
            out_rewards[r] = total
        out_labels = {}
        for lab in labels:
            name = f"annotations/aps/{lab}/states/values.bin"
            out_labels[lab] = bits(name) if name in names else np.zeros(n_states, dtype=bool)
        initial = bits("state-is-initial.bin")
        action_names = actions = None
        if "actions/choices/values.bin" in names:
            raw = tar.extractfile("actions/choices/strings.bin").read()
            offsets = arr("actions/choices/string-mapping.bin", "<u8").astype(np.int64)
            action_names = [raw[offsets[i]:offsets[i + 1]].decode() for i in range(len(offsets) - 1)]
            actions = arr("actions/choices/values.bin", "<u4").copy()
    matrix = sp.csr_matrix((vals, cols, indptr), shape=(n_choices, n_states))
    return Explicit(groups=groups, matrix=matrix, rewards=out_rewards, labels=out_labels, initial=initial,
                    action_names=action_names, actions=actions)


def check_stochastic(model, source: str, tol: float = 1e-9, valuation: dict | None = None) -> None:
    """Every probability must lie in [0, 1] and every choice's must sum to one (Storm accepts a
    sum of 0.9, and an instantiation of 2*p with p = 0.7, silently)."""
    from generator.errors import ModelError

    ex = export(model)
    sums = np.asarray(ex.matrix.sum(axis=1)).ravel()
    data = ex.matrix.data
    bad_rows = np.abs(sums - 1.0) > tol
    if len(data) and (data.min() < -tol or data.max() > 1 + tol):
        outside = (data < -tol) | (data > 1 + tol)
        rows = np.repeat(np.arange(ex.matrix.shape[0]), np.diff(ex.matrix.indptr))[outside]
        bad_rows[rows] = True
    bad = np.flatnonzero(bad_rows)
    if not len(bad):
        return
    row = int(bad[0])
    lo, hi = ex.matrix.indptr[row], ex.matrix.indptr[row + 1]
    state = int(np.searchsorted(ex.groups, row, side="right") - 1)
    where = model.state_valuations.to_string(state) if model.has_state_valuations() else f"state {state}"
    label = ""
    if model.has_choice_labeling():
        label = " ".join(sorted(model.choice_labeling.get_labels_of_choice(row)))
    at = f" at {', '.join(f'{k}={v:g}' for k, v in valuation.items())}" if valuation else ""
    values = ", ".join(f"{v:.6g}" for v in ex.matrix.data[lo:hi])
    raise ModelError(f"the probabilities of a command{at} are not a distribution: [{values}] sum to "
                     f"{sums[row]:.12g} (in {' '.join(where.split())}{', action ' + label if label else ''}; "
                     f"{len(bad)} choice(s) in all)", file=source)


def can_reach(P: sp.spmatrix, target: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """States (inside ``allowed``, or in ``target``) with a positive-probability path to ``target``:
    a breadth-first search backwards from a virtual node joined to every target state."""
    from scipy.sparse.csgraph import breadth_first_order

    n = P.shape[0]
    A = P.tocoo()
    ok = allowed | target
    keep = (A.data != 0) & ok[A.row] & ok[A.col] & ~target[A.row]
    targets = np.flatnonzero(target)
    src = np.concatenate([A.col[keep], np.full(len(targets), n)])     # reversed edges v -> u
    dst = np.concatenate([A.row[keep], targets])
    G = sp.csr_matrix((np.ones(len(src), dtype=np.int8), (src, dst)), shape=(n + 1, n + 1))
    order = breadth_first_order(G, n, directed=True, return_predecessors=False)
    reach = np.zeros(n + 1, dtype=bool)
    reach[order] = True
    return reach[:n]


def reach_probability(P: sp.csr_matrix, target: np.ndarray, avoid: np.ndarray) -> np.ndarray:
    """P(avoid U target) per state of a DTMC, by a direct sparse solve."""
    allowed = ~avoid & ~target
    can = can_reach(P, target, allowed)
    x = np.zeros(P.shape[0])
    x[target] = 1.0
    maybe = can & ~target
    if maybe.any():
        A = sp.identity(int(maybe.sum()), format="csc") - P[maybe][:, maybe].tocsc()
        b = np.asarray(P[maybe][:, target].sum(axis=1)).ravel()
        x[maybe] = spla.spsolve(A, b) if A.shape[0] > 1 else b / A.toarray()[0, 0]
    return x


def expected_reward(P: sp.csr_matrix, reward: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Expected total reward until ``target`` (infinite where the target is not reached almost surely)."""
    n = P.shape[0]
    everything = np.ones(n, dtype=bool)
    reaches = can_reach(P, target, everything)
    # states that can get to a state that cannot reach the target have P(reach) < 1
    doomed = ~reaches
    unsure = can_reach(P, doomed, ~target) if doomed.any() else doomed
    e = np.zeros(n)
    e[unsure] = np.inf
    solve = ~target & ~unsure
    if solve.any():
        A = sp.identity(int(solve.sum()), format="csc") - P[solve][:, solve].tocsc()
        b = reward[solve]
        e[solve] = spla.spsolve(A, b) if A.shape[0] > 1 else b / A.toarray()[0, 0]
    return e
