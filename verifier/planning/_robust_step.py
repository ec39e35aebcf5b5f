"""A robust monitor step's evaluation and certificate of its plan without Storm, where they hold.

:func:`evaluate_on_chain` evaluates a deterministic plan over the box on the plan's own chain from
the current state (twinguard.verifier.planning._robust_chain: nature's policy iteration, then the
inductive certificate) instead of two robust value iterations over the whole model.
:func:`certify_step` is :func:`twinguard.verifier.planning.robust.certify_rows` with both of Storm's
parts replaced where a certificate of twinguard's own holds: the worst-case bounds proven by the
inductive certificate over the box (parameter lifting runs only where it did not pass), and the
plan's sound values at the box's corners from the engine's certified chain evaluation
(twinguard.verifier.planning.policy_values) instead of Storm's. The certificate's fields are
certify_rows's, plus ``certificate``: which proof stands ("inductive" or "lifting").
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.errors import CertificateError
from twinguard.verifier.core.tolerances import at_least, at_most

from ._robust_box import Box
from ._robust_chain import RobustChain, Terms, prove, steps_bound
from .affine import AffineModel
from .policy_values import Chain, Policy, evaluate


@dataclass
class ChainEvaluation:
    """A plan's worst case over a box on its chain from ``state``: the certified bounds of both
    objectives (None where the certificate did not pass), nature's corners, the chain."""

    chain: Chain
    safety: Bounds | None
    cost: Bounds | None
    corners: dict[str, np.ndarray]  # objective -> nature's corner per chain state
    seconds: float

    @property
    def proven(self) -> bool:
        return self.safety is not None and self.cost is not None


class Warm:
    """Nature's corners of the last evaluation per objective, per model state: the start of the next
    step's policy iteration (on by ``enabled``; any start gives the same optimum, up to ties)."""

    def __init__(self, n_states: int, enabled: bool = False):
        self.enabled = enabled
        self.last: dict[str, np.ndarray] = {}
        self.n_states = n_states

    def start(self, objective: str, states: np.ndarray) -> np.ndarray | None:
        got = self.last.get(objective)
        return got[states] if self.enabled and got is not None else None

    def keep(self, objective: str, states: np.ndarray, corners: np.ndarray) -> None:
        if not self.enabled:
            return
        got = self.last.setdefault(objective, np.zeros(self.n_states, dtype=np.int64))
        got[states] = corners


def evaluate_on_chain(
    am: AffineModel,
    terms: Terms,
    box: Box,
    rows: np.ndarray,
    state: int,
    *,
    precision: float,
    warm: Warm | None = None,
) -> ChainEvaluation:
    """The plan ``rows`` (a global row per state) over ``box`` from ``state``, on its chain;
    ``precision``: the widest relative bounds accepted (_robust_chain.prove)."""
    t0 = time.perf_counter()
    chain = Policy(am, rows).chain(int(state))
    rc = RobustChain(am, terms, chain, box)
    corners: dict[str, np.ndarray] = {}
    out: dict[str, Bounds | None] = {"safety": None, "cost": None}
    got = steps_bound(rc, warm.start("steps", chain.states) if warm else None)
    if got is not None:
        T, corners["steps"] = got
        for objective in ("safety", "cost"):
            p = prove(rc, objective, T, precision, warm.start(objective, chain.states) if warm else None)
            if p is not None:
                out[objective] = Bounds(p.value, p.lower, p.upper)
                corners[objective] = p.corners
    if warm is not None:
        for objective, c in corners.items():
            warm.keep(objective, chain.states, c)
    return ChainEvaluation(
        chain=chain, safety=out["safety"], cost=out["cost"], corners=corners, seconds=time.perf_counter() - t0
    )


def corner_values(am: AffineModel, chain: Chain, box: Box) -> list[dict]:
    """The plan's sound safety and cost at every corner of the box (the engine's certified
    evaluation of its chain there), in Storm's corner records' form."""
    out = []
    for q in box.corners():
        ev = evaluate(am, chain, q)
        out.append({"q": q, "safety": ev.safety.as_dict(), "cost": ev.cost.as_dict()})
    return out


def combine(
    corners: list[dict],
    lifted: dict,
    vi_safety: Bounds,
    vi_cost: Bounds,
    *,
    engine: str,
    chain_states: int,
    source: str,
) -> dict:
    """certify_rows's record from the corners' values and the proven bounds (``lifted``: safety,
    cost; None: not proven): worst_case_safety = {value, upper: the least safety at a corner
    (attained in B, so an upper bound of the minimum), lower: the proven bound}; worst_case_cost
    likewise. A proven bound beyond a value attained at a corner is a CertificateError."""
    ws = min(corners, key=lambda k: k["safety"]["value"])["safety"]
    wc = max(corners, key=lambda k: k["cost"]["value"])["cost"]
    s_lower = vi_safety.lower if lifted["safety"] is None else lifted["safety"]
    c_upper = vi_cost.upper if lifted["cost"] is None else lifted["cost"]
    safety = Bounds(ws["value"], min(s_lower, ws["value"]), ws["upper"])
    cost = Bounds(wc["value"], wc["lower"], max(c_upper, wc["value"]))
    ok = at_most(s_lower, ws["upper"]) and at_least(c_upper, wc["lower"]) and at_most(vi_safety.lower, ws["upper"])
    if not ok:
        raise CertificateError(
            f"the robust certificate failed: the proven bounds (safety >= {s_lower!r}, cost <= "
            f"{c_upper!r}) contradict {source} at a corner of the box ({ws}, {wc})"
        )
    return {
        "chain_states": chain_states,
        "engine": engine,
        "worst_case_safety": safety.as_dict(),
        "worst_case_cost": cost.as_dict(),
        "value_iteration": {"safety": vi_safety.as_dict(), "cost": vi_cost.as_dict()},
        "lifting": {"safety": lifted["safety"], "cost": lifted["cost"]},
        "corners": corners,
        "proven": lifted["safety"] is not None and lifted["cost"] is not None,
        "ok": True,
    }
