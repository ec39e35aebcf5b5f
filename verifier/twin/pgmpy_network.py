"""The paper's dynamic network unrolled in pgmpy: an exact, slow reference for the numpy filter and
prediction of :mod:`.network`, and the ``pgmpy`` engine of the prediction.

:func:`unroll` builds a ``DiscreteBayesianNetwork`` with one node per slice and variable
(D_t, U_t and, when filtering, O_t); :func:`pgmpy_filter` and :func:`pgmpy_predict` then ask
``VariableElimination`` for one D_t at a time, each query a fresh elimination in a fixed
topological order, so no marginal depends on the queries before it or on Python's hash seed.  The
results still vary in the last bits from run to run (differences of order 1e-17), so compare them
with a tolerance, never bit for bit.
pgmpy's own ``DBNInference`` is not used: it was found to give wrong marginals on this network from
t = 2 on, which is why the network is unrolled and eliminated explicitly.

pgmpy is imported when a function first needs it, so importing this module costs nothing.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from twinguard.verifier.core.errors import UsageError

from ._checks import (
    check_distribution,
    check_horizon,
    check_likelihood,
    check_qs,
    class_of,
    levels_of_size,
    observation_index,
)
from .dynamics import transition
from .forecast import PolicyLike, policy_arrays
from .network import ActionClass, StateLike

__all__ = ["unroll", "pgmpy_filter", "pgmpy_predict"]


def _pgmpy() -> tuple[Any, Any, Any]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from pgmpy.factors.discrete import TabularCPD
        from pgmpy.inference import VariableElimination
        from pgmpy.models import DiscreteBayesianNetwork
    return DiscreteBayesianNetwork, TabularCPD, VariableElimination


def unroll(
    p0: ArrayLike,
    qs: Mapping[str, float],
    n_steps: int,
    *,
    C: ArrayLike | None = None,
    policy: PolicyLike | None = None,
) -> Any:
    """The paper's network unrolled over ``n_steps`` as a pgmpy ``DiscreteBayesianNetwork``.

    Nodes "D0".."D{n}", "U0".."U{n-1}" and, if C is given, "O1".."O{n}".  Without a policy the U_t
    are roots with a uniform CPD (they are observed as evidence when filtering); with a policy
    U_t | D_t follows pi_t.  State/class names are the integers 0..card-1 (classes in qs order).
    """
    Net, CPD, _ = _pgmpy()
    p0 = np.asarray(p0, dtype=float)
    levels = levels_of_size(p0.size, "p0")
    n = p0.size
    p0 = check_distribution(p0, "p0", n)
    qs = check_qs(qs)
    k = len(qs)
    n_steps = check_horizon(n_steps)
    Cm = check_likelihood(C, n) if C is not None else None
    pis = policy_arrays(policy, qs, n, n_steps) if policy is not None else None
    # values[d', d * k + u] = T_u[d, d']  (last evidence variable, U, varies fastest)
    stacked = np.stack([transition(q, levels) for q in qs.values()])  # (k, d, d')
    step_values = stacked.transpose(2, 1, 0).reshape(n, n * k)

    edges, cpds = [], [CPD("D0", n, p0.reshape(n, 1))]
    for t in range(n_steps):
        edges += [(f"D{t}", f"D{t + 1}"), (f"U{t}", f"D{t + 1}")]
        cpds.append(CPD(f"D{t + 1}", n, step_values, evidence=[f"D{t}", f"U{t}"], evidence_card=[n, k]))
        if pis is None:
            cpds.append(CPD(f"U{t}", k, np.full((k, 1), 1.0 / k)))
        else:
            edges.append((f"D{t}", f"U{t}"))
            cpds.append(CPD(f"U{t}", k, pis[t], evidence=[f"D{t}"], evidence_card=[n]))
        if Cm is not None:
            edges.append((f"D{t + 1}", f"O{t + 1}"))
            cpds.append(CPD(f"O{t + 1}", n, Cm, evidence=[f"D{t + 1}"], evidence_card=[n]))
    net = Net(edges) if edges else Net()
    if not edges:
        net.add_node("D0")
    net.add_cpds(*cpds)
    net.check_model()
    return net


def _query(net, variable: str, evidence: dict) -> np.ndarray:
    """One marginal, by a fresh variable elimination with a fixed (topological) order: each query is
    independent of the others and of Python's hash seed."""
    _, _, VE = _pgmpy()
    engine = VE(net)
    order = [v for v in _topological(net) if v != variable and v not in (evidence or {})]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        factor = engine.query(
            [variable], evidence=evidence or None, joint=True, show_progress=False, elimination_order=order
        )
    values = np.asarray(factor.values, dtype=float)
    states = factor.state_names[variable]
    out = np.empty_like(values)
    out[np.asarray(states, dtype=int)] = values
    return out


def _topological(net) -> list[str]:
    def key(v: str):
        return (int(v[1:]), {"D": 0, "U": 1, "O": 2}[v[0]])

    return sorted(net.nodes(), key=key)


def pgmpy_filter(
    b0: ArrayLike,
    C: ArrayLike,
    qs: Mapping[str, float],
    actions: Sequence[ActionClass],
    observations: Sequence[StateLike],
) -> np.ndarray:
    """Reference filter: p(D_t | o_1..o_t, u_0..u_{t-1}) by variable elimination, one D_t at a time."""
    if len(actions) != len(observations):
        raise UsageError(f"{len(actions)} actions but {len(observations)} observations")
    qs = check_qs(qs)
    b0 = np.asarray(b0, dtype=float)
    levels = levels_of_size(b0.size, "b0")
    classes = list(qs)
    us = [classes.index(class_of(a, qs)) for a in actions]
    os_ = [observation_index(o, b0.size, levels) for o in observations]
    T = len(us)
    net = unroll(b0, qs, T, C=C)
    out = np.empty((T + 1, b0.size))
    out[0] = check_distribution(b0, "b0", b0.size)
    for t in range(1, T + 1):
        evidence = {f"U{s}": us[s] for s in range(t)}
        evidence.update({f"O{s}": os_[s - 1] for s in range(1, t + 1)})
        out[t] = _query(net, f"D{t}", evidence)
    if not np.all(np.isfinite(out)):
        raise UsageError(
            "pgmpy returned NaN: some observation is impossible under the model", hint="smooth the likelihood"
        )
    return out


def pgmpy_predict(p0: ArrayLike, qs: Mapping[str, float], policy: PolicyLike, horizon: int) -> np.ndarray:
    """Reference prediction: p(D_t), t = 0..horizon, with U_t | D_t ~ pi_t, one D_t at a time."""
    horizon = check_horizon(horizon)
    net = unroll(p0, qs, horizon, policy=policy)
    p0 = np.asarray(p0, dtype=float)
    out = np.empty((horizon + 1, p0.size))
    out[0] = p0
    for t in range(1, horizon + 1):
        out[t] = _query(net, f"D{t}", {})
    return out
