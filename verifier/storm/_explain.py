"""Storm's part of an explanation: models built from arrays (a policy's chain, the sub-model of a
witness) and the k most probable paths of a chain into a set of states (Storm's k-shortest-paths
generator, which ranks paths by probability: shortest paths on -log p)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from stormpy.developer import storage
from stormpy.developer import utility as storm_utility

from twinguard.verifier.core.errors import StormFailure
from twinguard.verifier.core.graph import can_reach

from ._calls import STORM_ERRORS, call, storm_log, storm_message
from ._handles import Model

INIT = "init"
_TARGET = "twinguard_target"  # the label the path generator aims at (not a label of any model)
# Storm's path generator dies by SIGSEGV when the most probable path to a state has a probability
# that underflows to 0 (below about 1e-308); such states are cut off, with margin, below this
# log-probability (about 1e-300).
_LOG_REPRESENTABLE = -690.0


def model_of(matrix: sp.csr_matrix, groups: np.ndarray, labels: dict[str, np.ndarray], initial: int) -> Model:
    """A Storm model with this choice x state ``matrix`` (each row a distribution) and row
    ``groups`` (state -> its rows; int64[S+1]): a DTMC where every state has one choice, else an
    MDP. ``labels``: name -> bool[S]; ``initial`` is the only initial state (label "init")."""
    M = sp.csr_matrix(matrix)
    M.sort_indices()
    groups = np.asarray(groups, dtype=np.int64)
    n, rows = len(groups) - 1, M.shape[0]
    chain = rows == n and bool(np.all(np.diff(groups) == 1))
    coo = M.tocoo()
    if chain:
        b = storage.SparseMatrixBuilder[float](rows=n, columns=n, entries=M.nnz)
        b.add_next_values(coo.row.tolist(), coo.col.tolist(), coo.data.tolist())
    else:
        b = storage.SparseMatrixBuilder[float](
            rows=rows, columns=n, entries=M.nnz, force_dimensions=True, has_custom_row_grouping=True, row_groups=n
        )
        for s in range(n):
            b.new_row_group(int(groups[s]))
            lo, hi = M.indptr[groups[s]], M.indptr[groups[s + 1]]
            if hi > lo:
                b.add_next_values(coo.row[lo:hi].tolist(), coo.col[lo:hi].tolist(), coo.data[lo:hi].tolist())
    labeling = storage.StateLabeling(n)
    for name, states in {**labels, INIT: _one(n, initial)}.items():
        labeling.add_label(name)
        labeling.set_states(name, storage.BitVector(n, np.flatnonzero(states).tolist()))
    comps = storage.SparseModelComponents[float](transition_matrix=b.build(), state_labeling=labeling)
    return storage.SparseDtmc[float](comps) if chain else storage.SparseMdp[float](comps)


def _one(n: int, state: int) -> np.ndarray:
    out = np.zeros(n, dtype=bool)
    out[int(state)] = True
    return out


def most_probable_paths(P: sp.csr_matrix, initial: int, target: np.ndarray, k: int) -> list[tuple[list[int], float]]:
    """The ``k`` most probable paths of the chain ``P`` (S x S) from ``initial`` into ``target``
    (bool[S]), most probable first: (the states from ``initial`` to the first target state, Storm's
    probability of the path). Fewer when fewer exist; none when no target state is reachable (Storm's
    generator crashes the process on a chain whose target is unreachable, so that is decided on the
    graph first). A path may visit a state more than once; it ends at its first target state. A state
    whose most probable path from ``initial`` is below about 1e-300 is cut off (Storm's generator
    crashes on a probability that underflows), so no path listed is less probable than that."""
    if k < 1:
        raise ValueError(f"k must be positive, got {k}")
    target = np.asarray(target, dtype=bool)
    if target[initial]:
        return [([int(initial)], 1.0)]
    P = sp.csr_matrix(P)
    P.eliminate_zeros()
    if not can_reach(P, target, np.ones(P.shape[0], dtype=bool))[initial]:
        return []
    P, target = _representable(P, target, initial)
    if not target.any():
        return []
    chain = model_of(P, np.arange(P.shape[0] + 1), {_TARGET: target}, initial)
    generator = call(storm_utility.ShortestPathsGenerator, chain, _TARGET, what="preparing the k most probable paths")
    out = []
    for rank in range(1, k + 1):
        with storm_log() as log:
            try:
                states = list(generator.get_path_as_list(rank))
                probability = float(generator.get_distance(rank))
            except STORM_ERRORS as e:
                err = e
            else:
                err = None
        if err is not None:
            if "does not exist" in str(err):  # fewer than k paths (an acyclic chain has finitely many)
                break
            raise StormFailure(f"Storm failed while finding path {rank}: {storm_message(err, log['text'])}")
        states.reverse()  # the generator lists a path from its end
        out.append(([int(s) for s in states], probability))
    return out


def _representable(P: sp.csr_matrix, target: np.ndarray, initial: int) -> tuple[sp.csr_matrix, np.ndarray]:
    """``P`` with every state whose most probable path from ``initial`` has a log-probability below
    :data:`_LOG_REPRESENTABLE` made absorbing (a self-loop) and not a target; the target too."""
    weights = P.copy()
    weights.data = -np.log(weights.data) + 1e-9  # a probability-1 step still weighs (an edge, not a gap)
    best = -dijkstra(weights, directed=True, indices=[int(initial)])[0]
    cut = ~(best >= _LOG_REPRESENTABLE)  # unreachable states (-inf) among them
    if not cut.any():
        return P, target
    keep = sp.diags((~cut).astype(float)) @ P
    loops = sp.diags(cut.astype(float))
    out = sp.csr_matrix(keep + loops)
    out.eliminate_zeros()
    return out, target & ~cut
