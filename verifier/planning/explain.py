"""Why a verdict: the explanation of one scheduler on one model at one state
(``twinguard.explanation/1``, :func:`explain`).

* **Crash paths** -- the ``k`` most probable paths of the scheduler's chain from the start into a
  crash state (Storm's k-shortest paths on -log p; goal and crash absorbing, so a path ends at its
  first crash and never passes a goal). Each path's probability is recomputed exactly, as the
  product of the model's transition probabilities (doubles, multiplied as rationals), and reported
  with the two doubles around it; Storm's own product must agree. Distinct paths are disjoint
  events, so the k paths cover a share sum / P(crash) of the crash probability, with bounds.
* **Critical states** -- P(crash) = sum over states s of visits(s) x c(s): the expected number of
  visits of s before the chain ends, times the probability c(s) that the next step enters a crash
  state. The visits come with an inductive certificate (:func:`twinguard.verifier.core.inductive.
  fixed_point_bounds`), c(s) is exact, so every mass has sound bounds; their sum must meet Storm's
  sound bounds of P(crash), else the explanation is a certificate error.
* **Witness** -- for a violated verdict, a critical subsystem that Storm proves unsafe on its own
  (:mod:`.witness`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from twinguard.verifier import storm
from twinguard.verifier.core import schemas
from twinguard.verifier.core.bounds import Bounds, verdict_of
from twinguard.verifier.core.errors import CertificateError
from twinguard.verifier.core.files import write_text
from twinguard.verifier.core.graph import can_reach
from twinguard.verifier.core.inductive import EPS, fixed_point_bounds
from twinguard.verifier.core.options import CRITICAL_LISTED, CRITICAL_STORED, DEFAULT_PATHS
from twinguard.verifier.core.tolerances import ROUNDING, at_least, at_most

from ._chain import PolicyChain, policy_chain
from .checker import Checker, probability
from .witness import EVERY, find_witness

HOW = {
    "paths": "Storm's k-shortest paths (on -log p) of the scheduler's chain, goal and crash absorbing; "
    "each probability the exact product of the model's transition probabilities",
    "critical": "expected visits (inductive certificate) x the exact one-step probability of entering a "
    "crash state; the masses sum to P[!goal U crash]",
    "witness": "the model restricted to the witness's states, every other successor redirected to a sink "
    "labelled goal (safe), checked by Storm's sound engine on that sub-model alone",
}


@dataclass
class ExplainModel:
    """What every explanation on one model needs: the Storm MDP (its initial state the start),
    its arrays with the spec's labels, every state's valuation, and the checker."""

    mdp: Any  # a Storm MDP
    arrays: storm.ModelArrays
    table: np.ndarray
    variables: list[str]
    booleans: set[str]
    checker: Checker

    @classmethod
    def of(cls, built, mdp, checker: Checker) -> ExplainModel:
        spec = checker.spec
        arrays = storm.export_arrays(mdp, labels=(spec.goal, spec.crash))
        table = storm.state_values(mdp, built.program, built.variables)
        return cls(mdp, arrays, table, list(built.variables), storm.boolean_variables(built.program), checker)

    @property
    def start(self) -> int:
        return storm.initial_state(self.mdp, what="an explanation")


def fraction_bounds(x: Fraction) -> Bounds:
    """An exact rational as the nearest double with the doubles just below and above it."""
    v = float(x)
    lo = v if Fraction(v) <= x else math.nextafter(v, -math.inf)
    hi = v if Fraction(v) >= x else math.nextafter(v, math.inf)
    return Bounds(v, max(lo, 0.0), hi)


def _down(x: float) -> float:
    return max(0.0, math.nextafter(x, -math.inf))


def _up(x: float) -> float:
    return math.nextafter(x, math.inf)


def _paths(chain: PolicyChain, k: int) -> tuple[list[dict], Fraction]:
    """The k most probable crash paths as documents, and the exact sum of their probabilities."""
    target = np.zeros(chain.graph.shape[0], dtype=bool)
    target[: chain.n] = chain.crash
    out, total = [], Fraction(0)
    for nodes, storm_p in storm.most_probable_paths(chain.graph, 0, target, k):
        steps, end = chain.steps(nodes)
        exact = chain.exact(steps, end)
        if not (at_most(storm_p, float(exact)) and at_least(storm_p, float(exact))):
            raise CertificateError(
                f"Storm's probability {storm_p!r} of a crash path differs from the exact product "
                f"{float(exact)!r} of its transitions"
            )
        total += exact
        docs = []
        for s in steps:
            d: dict = {"state": chain.valuation(s.state), "action": s.action}
            if chain.single[s.state] < 0:
                d["action_probability"] = s.action_probability
            docs.append(d)
        out.append({"probability": fraction_bounds(exact).as_dict(), "steps": docs, "end": chain.valuation(end)})
    return out, total


def _critical(chain: PolicyChain, crash: Bounds) -> dict:
    """The crash probability decomposed by state (module docstring), listed and stored."""
    P = chain.P
    ends = chain.goal | chain.crash
    rows: list[tuple[int, Bounds, Bounds, Fraction]] = []  # state, mass, visits, crash step
    if chain.crash[0]:  # the start itself is a crash state: all the mass is there
        rows.append((0, Bounds.exact(1.0), Bounds.exact(1.0), Fraction(1)))
    else:
        live = can_reach(P, chain.crash, ~ends) & ~ends
        idx = np.flatnonzero(live)
        if idx.size:
            A = P[idx][:, idx].T.tocsr()
            merged = 0.0 if not chain.randomised else float(np.max(np.diff(chain.arrays.groups)) + 1) * EPS
            got = fixed_point_bounds(A, (idx == 0).astype(float), entry_error=merged)
            if got is None:
                return {"certified": False, "note": "the expected visits' certificate did not pass"}
            x, lo, hi = got
            into = np.asarray(P[idx][:, chain.crash].sum(axis=1)).ravel() > 0
            exact = chain.crash_steps(idx[into])
            for j, c in zip(np.flatnonzero(into).tolist(), exact):
                v = Bounds(float(x[j]), float(lo[j]), float(hi[j]))
                m_lo, m_hi = Fraction(v.lower) * c, Fraction(v.upper) * c
                mass = Bounds(
                    min(max(float(Fraction(v.value) * c), fraction_bounds(m_lo).lower), fraction_bounds(m_hi).upper),
                    fraction_bounds(m_lo).lower,
                    fraction_bounds(m_hi).upper,
                )
                rows.append((int(idx[j]), mass, v, c))
    rows.sort(key=lambda r: (-r[1].value, r[0]))
    total = Bounds(
        math.fsum(r[1].value for r in rows),
        _down(math.fsum(r[1].lower for r in rows)),
        _up(math.fsum(r[1].upper for r in rows)),
    )
    if total.lower > crash.upper * (1 + ROUNDING) or total.upper < crash.lower * (1 - ROUNDING):
        raise CertificateError(
            f"the critical states' crash masses sum to [{total.lower!r}, {total.upper!r}], outside Storm's "
            f"bounds [{crash.lower!r}, {crash.upper!r}] of the crash probability"
        )
    listed = [
        {
            "state": chain.valuation(i),
            "mass": mass.as_dict(),
            "share": mass.value / crash.value if crash.value > 0 else None,
            "visits": visits.as_dict(),
            "crash_step": float(c),
        }
        for i, mass, visits, c in rows[:CRITICAL_LISTED]
    ]
    stored = rows[:CRITICAL_STORED]
    return {
        "certified": True,
        "states": len(rows),
        "total": total.as_dict(),
        "listed": listed,
        "table": {
            "variables": chain.variables + ["mass"],
            "rows": [[*chain.valuation(i).values(), mass.value] for i, mass, _, _ in stored],
            "stored_mass": math.fsum(r[1].value for r in stored),
        },
    }


def _share(paths_total: Fraction, crash: Bounds) -> dict | None:
    """The share of the crash probability the paths cover, with bounds (None without a crash)."""
    if crash.value <= 0:
        return None
    lo = fraction_bounds(paths_total / Fraction(crash.upper)).lower
    hi = 1.0 if crash.lower <= 0 else min(1.0, fraction_bounds(paths_total / Fraction(crash.lower)).upper)
    v = min(max(float(paths_total) / crash.value, lo), hi) if crash.value > 0 else hi
    return Bounds(v, lo, hi).as_dict()


def _witness_doc(w: dict, em: ExplainModel, threshold: float) -> dict:
    scope, safety, n = w["scope"], w["safety"], len(w["_states"])
    if scope == EVERY:
        which = f"every state within {w['depth']} steps of the start under any choices, goal states left out"
        proves = "Pmax[!crash U goal] of the sub-MDP (every choice kept)"
        so = "under every scheduler, so no scheduler of the model reaches p"
    else:
        which = "states of the scheduler's chain"
        proves = "P[!crash U goal] of the scheduler's chain restricted to them"
        so = "so the scheduler's safety in the model is below p"
    rows = em.table[w["_states"]]
    flags = [v in em.booleans for v in em.variables]
    return {
        "scope": scope,
        "claim": f"On these {n} states alone ({which}), every other successor redirected to a sink that counts "
        f"as safe, Storm proves {proves} <= {safety.upper:.6g} < p = {threshold:g}. Every unsafe path of the "
        f"sub-model is an unsafe path of the model, {so}.",
        "confirmed": w["confirmed"],
        "safety": safety.as_dict(),
        "threshold": threshold,
        "size": n,
        "of_states": w["universe"],
        "submodel_states": w["submodel_states"],
        "checks": w["checks"],
        "depth": w.get("depth"),
        "states": {
            "variables": em.variables,
            "rows": [[bool(x) if f else int(x) for x, f in zip(r, flags)] for r in rows.tolist()],
        },
    }


def explain(
    em: ExplainModel,
    probs: np.ndarray,
    threshold: float,
    *,
    subject: dict,
    k: int = DEFAULT_PATHS,
    max_safety: Bounds | None = None,
) -> dict:
    """The explanation document of the policy ``probs`` (a probability per choice row of
    ``em.arrays``) from ``em``'s start; ``max_safety``: Pmax from the start, where known (it is
    computed when the witness needs it)."""
    t_all, t = time.perf_counter(), {}
    checker, spec = em.checker, em.checker.spec
    goal, crash_lab = em.arrays.labels[spec.goal], em.arrays.labels[spec.crash]
    t0 = time.perf_counter()
    chain = policy_chain(em.arrays, probs, em.start, goal, crash_lab, em.table, em.variables, em.booleans)
    model = storm.model_of(chain.P, np.arange(chain.n + 1), {spec.goal: chain.goal, spec.crash: chain.crash}, 0)
    stopping = checker.stops(model)
    safety = checker.safety(model, dtmc=True, stopping=stopping)
    crash = probability(checker.value(model, "dtmc_unsafe"))
    t["chain"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    paths, paths_total = _paths(chain, k)
    t["paths"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    critical = _critical(chain, crash)
    t["critical"] = time.perf_counter() - t0
    verdict = verdict_of(safety, threshold)
    witness, note = None, None
    if verdict == "violated":
        t0 = time.perf_counter()
        every = None
        if max_safety is None:
            max_safety = checker.safety(em.mdp, dtmc=False, stopping=checker.stops(em.mdp))
        if max_safety.upper < threshold:  # no scheduler meets p: a witness for all of them
            every = em.arrays
        witness = _witness_doc(find_witness(chain, checker, threshold, every=every), em, threshold)
        t["witness"] = time.perf_counter() - t0
    elif verdict == "holds":
        note = "the scheduler's safety is proven >= p: there is no violation to witness"
    else:
        note = "the safety bounds straddle p: neither the verdict nor a witness is proven"
    t["total"] = time.perf_counter() - t_all
    return {
        "schema": schemas.EXPLANATION,
        "subject": subject,
        "labels": {"goal": spec.goal, "crash": spec.crash},
        "variables": em.variables,
        "chain": {"states": chain.n, "transitions": int(chain.P.nnz), "randomised": chain.randomised},
        "threshold": threshold,
        "safety": safety.as_dict(),
        "verdict": verdict,
        "crash_probability": crash.as_dict(),
        "stopping": stopping,
        "k": k,
        "paths": paths,
        "coverage": {
            "paths": len(paths),
            "probability": fraction_bounds(paths_total).as_dict(),
            "share": _share(paths_total, crash),
        },
        "critical_states": critical,
        "witness": witness,
        "witness_note": note,
        "how": HOW,
        "timings": t,
    }


def write_explanation(path: Path, doc: dict) -> Path:
    """Write an explanation as compact JSON (strict: no inf or nan), atomically."""
    import json

    from twinguard.verifier.core.runs import json_safe

    return write_text(Path(path), json.dumps(json_safe(doc), separators=(",", ":")) + "\n")
