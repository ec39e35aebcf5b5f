"""Storm's interval MDPs, built from arrays: every entry an interval [lo, hi], nature resolving the
uncertainty against the property (``UncertaintyResolutionMode.ROBUST``).

The cross-check of twinguard's own robust value iteration (twinguard.verifier.planning._robust_vi). Storm's
interval semantics lets nature pick any distribution inside the entries' intervals (the interval
polytope); for a row ``q : a + (1 - q) : b`` that is exactly the segment q in [lo, hi], for other
rows it may be larger, so Storm's robust safety is at most twinguard's. Measured limits of stormpy
2.0 (cookbook §7): schedulers come out for P properties; R properties have no scheduler (a
NotImplementedException), so costs are checked by value only.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
import stormpy
from stormpy.developer import storage

from ._calls import call
from ._check import scheduler_choices
from ._handles import Model

U = stormpy.UncertaintyResolutionMode


def interval_mdp(
    groups: np.ndarray,
    lower: sp.csr_matrix,
    upper: sp.csr_matrix,
    labels: dict[str, np.ndarray],
    reward: tuple[str, np.ndarray, np.ndarray] | None = None,
) -> Model:
    """A Storm interval MDP: ``lower``/``upper`` (choices x states, the same pattern) bound each
    entry, ``labels`` name -> bool[states] (the first state of ``labels["init"]`` is initial),
    ``reward`` (name, lower, upper) per choice."""
    lower, upper = lower.tocsr(), upper.tocsr()
    lower.sort_indices()
    upper.sort_indices()
    R, S = lower.shape
    b = storage.SparseMatrixBuilder[stormpy.Interval](
        rows=R, columns=S, entries=lower.nnz, force_dimensions=True, has_custom_row_grouping=True, row_groups=S
    )
    lo_d, hi_d = lower.data.tolist(), upper.data.tolist()
    cols = lower.indices.tolist()
    indptr = lower.indptr
    for s in range(S):
        b.new_row_group(int(groups[s]))
        for r in range(int(groups[s]), int(groups[s + 1])):
            for k in range(indptr[r], indptr[r + 1]):
                b.add_next_value(r, cols[k], stormpy.Interval(lo_d[k], hi_d[k]))
    labeling = storage.StateLabeling(S)
    for name, states in labels.items():
        labeling.add_label(name)
        labeling.set_states(name, storage.BitVector(S, [int(i) for i in np.flatnonzero(states)]))
    rewards: dict[str, Any] = {}
    if reward is not None:
        name, rlo, rhi = reward
        rewards[name] = storage.SparseRewardModel[stormpy.Interval](
            optional_state_action_reward_vector=[stormpy.Interval(a, c) for a, c in zip(rlo.tolist(), rhi.tolist())]
        )
    comps = storage.SparseModelComponents[stormpy.Interval](
        transition_matrix=b.build(), state_labeling=labeling, reward_models=rewards
    )
    return storage.SparseMdp[stormpy.Interval](comps)


def robust_check(
    imdp: Model, formula: str, *, scheduler: bool, precision: float = 1e-6
) -> tuple[np.ndarray, np.ndarray | None]:
    """``formula`` on the interval MDP with nature against it: (value at every state as float64,
    the scheduler's local choice per state or None)."""
    prop = call(stormpy.parse_property, formula, what=f"parsing {formula}")
    env = stormpy.Environment()
    r = stormpy.Rational(repr(float(precision)))
    env.solver().min_max().precision = r
    res = call(
        stormpy.model_checking,
        imdp,
        prop,
        environment=env,
        only_initial_states=False,
        uncertainty_resolution_mode=U.ROBUST,
        extract_scheduler=scheduler,
        what=f"checking {formula} on the interval model",
    )
    values = np.fromiter(res.get_value_vector(), dtype=np.float64, count=imdp.nr_states)
    choices = None
    if scheduler:
        sched = res.get_scheduler()
        choices = scheduler_choices(sched, imdp.nr_states)  # 0 where Storm left the choice undefined
    return values, choices
