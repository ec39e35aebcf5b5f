"""Storm models as numpy/scipy arrays and back: the bulk export (Storm's UMB format, read in
memory), the distribution check of instantiated models, Storm DTMCs built from a policy's matrix,
and an MDP restricted to what its initial state reaches."""

from __future__ import annotations

import io
import os
import tarfile
import tempfile
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import stormpy
from scipy.sparse.csgraph import breadth_first_order
from stormpy.developer import storage

from twinguard.verifier.core.errors import ModelError
from twinguard.verifier.core.tolerances import STOCHASTIC

from ._calls import call
from ._handles import Model, Program


@dataclass
class ModelArrays:
    """A sparse model: row groups (state -> choices), the choice x state matrix, rewards, labels."""

    groups: np.ndarray  # int64[S+1]
    matrix: sp.csr_matrix  # choices x states
    rewards: dict[str, np.ndarray]  # name -> float64[choices] (state rewards folded in)
    labels: dict[str, np.ndarray]  # name -> bool[S]
    initial: np.ndarray  # bool[S]
    action_names: list[str] | None = None  # sorted action strings
    actions: np.ndarray | None = None  # uint32[choices]: index into action_names

    @property
    def state_of_choice(self) -> np.ndarray:
        return np.repeat(np.arange(self.n_states), np.diff(self.groups))

    def action_of(self, choice: int) -> str | None:
        """The action (command label) of a choice; None for an unlabelled command."""
        if self.actions is None or self.action_names is None:
            return None
        return self.action_names[int(self.actions[choice])] or None

    @property
    def n_states(self) -> int:
        return len(self.groups) - 1


def export_arrays(model: Model, rewards: tuple[str, ...] = (), labels: tuple[str, ...] = ()) -> ModelArrays:
    """The model's row groups, choice x state matrix, the named rewards (state rewards folded into
    their choices) and labels, the initial states and the action of every choice."""
    opts = stormpy.io.UmbExportOptions()
    opts.compression = stormpy.io.CompressionMode.NO_COMPRESSION
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "model.umb")
        call(stormpy.io.export_to_umb, model, path, options=opts, what="exporting the model")
        with open(path, "rb") as f:
            blob = f.read()
    with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
        names = set(tar.getnames())

        def read(name: str) -> bytes:
            member = tar.extractfile(name)
            if member is None:
                raise ModelError(f"Storm's export of the model holds {name} as something other than a file")
            return member.read()

        def arr(name: str, dtype: str) -> np.ndarray:
            return np.frombuffer(read(name), dtype=dtype)

        n_states = model.nr_states
        indptr = arr("choice-to-branches.bin", "<u8").astype(np.int64)
        n_choices = len(indptr) - 1
        if "state-to-choices.bin" in names:
            groups = arr("state-to-choices.bin", "<u8").astype(np.int64)
        else:
            groups = np.arange(n_states + 1, dtype=np.int64)
        cols = arr("branch-to-target.bin", "<u8").astype(np.int64)
        vals = arr("branch-to-probability.bin", "<f8").astype(np.float64)

        def bits(name: str) -> np.ndarray:
            raw = arr(name, "<u8").view(np.uint8)
            return np.unpackbits(raw, bitorder="little")[:n_states].astype(bool)

        out_rewards: dict[str, np.ndarray] = {}
        for r in rewards:
            total = np.zeros(n_choices)
            base = f"annotations/rewards/{r}"
            if f"{base}/choices/values.bin" in names:
                total += arr(f"{base}/choices/values.bin", "<f8")
            if f"{base}/states/values.bin" in names:
                total += np.repeat(arr(f"{base}/states/values.bin", "<f8"), np.diff(groups))
            out_rewards[r] = total
        out_labels: dict[str, np.ndarray] = {}
        for lab in labels:
            name = f"annotations/aps/{lab}/states/values.bin"
            out_labels[lab] = bits(name) if name in names else np.zeros(n_states, dtype=bool)
        initial = bits("state-is-initial.bin")
        action_names: list[str] | None = None
        actions: np.ndarray | None = None
        if "actions/choices/values.bin" in names:
            raw = read("actions/choices/strings.bin")
            offsets = arr("actions/choices/string-mapping.bin", "<u8").astype(np.int64)
            action_names = [raw[offsets[i] : offsets[i + 1]].decode() for i in range(len(offsets) - 1)]
            actions = arr("actions/choices/values.bin", "<u4").copy()
    matrix = sp.csr_matrix((vals, cols, indptr), shape=(n_choices, n_states))
    return ModelArrays(
        groups=groups,
        matrix=matrix,
        rewards=out_rewards,
        labels=out_labels,
        initial=initial,
        action_names=action_names,
        actions=actions,
    )


def check_stochastic(model: Model, source: str, tol: float = STOCHASTIC, valuation: dict | None = None) -> None:
    """Every probability must lie in [0, 1] and every choice's must sum to one (Storm accepts a
    sum of 0.9, and an instantiation of 2*p with p = 0.7, silently)."""
    ex = export_arrays(model)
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
    raise ModelError(
        f"the probabilities of a command{at} are not a distribution: [{values}] sum to "
        f"{sums[row]:.12g} (in {' '.join(where.split())}{', action ' + label if label else ''}; "
        f"{len(bad)} choice(s) in all)",
        file=source,
    )


def dtmc_from_matrix(P: sp.csr_matrix, state_reward: np.ndarray, reward: str, labels_from: Model) -> Model:
    """A Storm DTMC with transition matrix ``P`` (a policy's induced chain), the state reward
    ``state_reward`` named ``reward``, and the labeling of ``labels_from`` (the model it came from)."""
    P = P.tocsr()
    P.sort_indices()
    coo = P.tocoo()
    S = P.shape[0]
    b = storage.SparseMatrixBuilder[float](rows=S, columns=S, entries=P.nnz)
    b.add_next_values(coo.row.tolist(), coo.col.tolist(), coo.data.tolist())
    rewards = {reward: storage.SparseRewardModel[float](optional_state_reward_vector=np.asarray(state_reward).tolist())}
    comps = storage.SparseModelComponents[float](
        transition_matrix=b.build(), state_labeling=labels_from.labeling, reward_models=rewards
    )
    return storage.SparseDtmc[float](comps)


def restrict_to_reachable(mdp: Model, reward: str) -> tuple[Model, np.ndarray]:
    """The part of ``mdp`` reachable from its initial state, renumbered so that the initial state is
    state 0 (then the others in their old order): (the new MDP, new -> old state indices). Labels,
    the reward and the action names are kept; state valuations are not (read them from the old model)."""
    labels = list(mdp.labeling.get_labels())
    ex = export_arrays(mdp, rewards=(reward,), labels=tuple(lab for lab in labels if lab != "init"))
    S = ex.n_states
    init = int(np.flatnonzero(ex.initial)[0])
    coo = ex.matrix.tocoo()
    graph = sp.csr_matrix((np.ones(ex.matrix.nnz), (ex.state_of_choice[coo.row], coo.col)), shape=(S, S))
    reach = breadth_first_order(graph, init, directed=True, return_predecessors=False)
    order = np.concatenate([[init], np.sort(reach[reach != init])]).astype(np.int64)
    counts = np.diff(ex.groups)[order]
    rows = np.concatenate([np.arange(ex.groups[o], ex.groups[o + 1]) for o in order])
    sub = ex.matrix[rows][:, order].tocsr()
    sub.sort_indices()
    n, R = len(order), len(rows)
    b = storage.SparseMatrixBuilder[float](
        rows=R, columns=n, entries=sub.nnz, force_dimensions=True, has_custom_row_grouping=True, row_groups=n
    )
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    sc = sub.tocoo()
    for i in range(n):
        b.new_row_group(int(starts[i]))
        lo, hi = sub.indptr[starts[i]], sub.indptr[starts[i] + counts[i]]
        if hi > lo:
            b.add_next_values(sc.row[lo:hi].tolist(), sc.col[lo:hi].tolist(), sc.data[lo:hi].tolist())
    labeling = storage.StateLabeling(n)
    for lab in labels:
        labeling.add_label(lab)
        states = ex.initial if lab == "init" else ex.labels[lab]
        labeling.set_states(lab, storage.BitVector(n, [int(i) for i in np.flatnonzero(states[order])]))
    rewards = {
        reward: storage.SparseRewardModel[float](optional_state_action_reward_vector=ex.rewards[reward][rows].tolist())
    }
    comps = storage.SparseModelComponents[float](
        transition_matrix=b.build(), state_labeling=labeling, reward_models=rewards
    )
    if ex.actions is not None and ex.action_names is not None:
        choices = storage.ChoiceLabeling(R)
        acts = ex.actions[rows]
        for k, name in enumerate(ex.action_names):
            idx = np.flatnonzero(acts == k)
            if len(idx) and name:  # an unlabelled command has no choice label
                choices.add_label(name)
                choices.set_choices(name, storage.BitVector(R, idx.tolist()))
        comps.choice_labeling = choices
    return storage.SparseMdp[float](comps), order


def boolean_variables(program: Program) -> set[str]:
    """The names of the program's boolean variables (state tables hold them as 0/1)."""
    names = {v.name for v in program.global_boolean_variables}
    for m in program.modules:
        names |= {v.name for v in m.boolean_variables}
    return names


def state_values(model: Model, program: Program, variables: list[str]) -> np.ndarray:
    """int64[states, variables]: each state's variable values (booleans as 0/1), read from the
    model's state valuations."""
    sv = model.state_valuations
    em = program.expression_manager
    cols = [np.asarray(sv.get_values_states(em.get_variable(v)), dtype=np.int64) for v in variables]
    return np.stack(cols, axis=1) if cols else np.zeros((model.nr_states, 0), np.int64)
