"""The learning rule, read off the model itself: what an observed mission step says about each
parameter. One rule for twinguard's templates and for any parametric PRISM MDP.

Definitions (exact):

* A state is a *sub-step* state -- nothing is decided there -- when it is not done (goal, crash or
  done) and its only choice is an unlabelled command or a command of a sub-step action
  (``wear`` for twinguard's templates, a twin file's ``substeps``). Every other state that is
  not done is a *decision* state.
* A mission *step* from a decision state s flies one choice a and passes through sub-step states
  until it reaches a state that is not one (the next decision, or done): the observation is
  (s, a, s'). Its probability is the sum over the paths from (s, a) to s' through sub-step states
  of the product of the path's entries -- each entry's exact function from Storm (a polynomial in
  the parameters: :meth:`BuiltModel.functions`), so the step's probability is an exact polynomial.
* Where that polynomial is ``c * prod_i q_i^k_i * (1 - g_i q_i)^m_i``
  (:func:`twinguard.verifier.core.polynomials.factor`), the step is ``k_i`` successes and ``m_i``
  failures of each ``q_i``. With ``g_i = 1`` the Beta update Be(a, b) -> Be(a + k, b + m) is
  exact (conjugate). A success factor ``g q`` is exact too (the constant g cancels in the
  posterior). A failure factor ``1 - g q`` with ``g > 1`` (a growth law's level) is learned by the
  *growth approximation*: the likelihood ``(1 - q)^g`` in place of ``1 - g q``, i.e. it counts g
  failures, Be(a, b) -> Be(a, b + g) -- the rule twinguard has always used for growth laws; the
  log's header names the rule of every parameter ("approximate"). What is approximated, and why
  it is conservative: the approximate posterior is the exact one times the product of
  ``r(q) = (1 - q)^g / (1 - g q)`` over those failures (normalised); for g > 1, r is increasing on
  [0, 1/g) (its log-derivative g/(1 - g q) - g/(1 - q) > 0), so the approximate posterior dominates
  the exact one in the likelihood-ratio order, hence stochastically: its mean, VaR, CVaR, worst
  case and credible-box ends are never below the exact posterior's, and ``r(q) = 1 + g(g-1)q^2/2 +
  O(q^3)`` makes them agree to first order in q (``tests/monitor/test_growth_approximation.py``
  checks both against the exact posterior integrated numerically). The estimates err towards larger
  q: pessimistic where q is a damage or failure probability (the growth laws' case). For g < 1 the
  ratio decreases and the estimates would fall below the exact ones: such a factor is refused at
  start. Any other step probability (``1 - q_a - q_b``, ``q^2 + q``, two ways to the same
  successor whose sum does not factor, a parameter in a denominator, sub-steps that can loop) is
  refused before the mission starts (exit 2), naming the state, the action, the command and the
  updates.

The trials of a step, in order: entry by entry along its path (the UAV's panel 1, then panel 2),
within an entry parameter by parameter, successes first. A trial's factor g is the constant of an
entry ``g * q`` (a success) or of ``1 - g q`` (a failure): 1 for the paper's ``q`` and ``1 - q``.
Where several paths lead to s' (and their sum factors), the trials follow the sum's factors.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from typing import Any, NoReturn

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from twinguard.verifier import storm
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.polynomials import Factors, Polynomial, factor

CONJUGATE = "conjugate"  # Be(a + k, b + m): exact
APPROXIMATE = "approximate: (1 - g*q) ~ (1 - q)^g"  # a growth law's failure counts g failures
UNLEARNED = "not learned"  # no step of the model depends on the parameter


@dataclass(frozen=True)
class Trial:
    """One Bernoulli outcome of a step: its parameter, y (1 success, 0 failure) and factor g."""

    parameter: str
    y: int
    factor: float = 1.0


class StepRule:
    """The rule of one built model: its sub-step states, each entry's factors, the steps that two
    paths reach (their sums' factors), checked once; then :meth:`trials` of any observed step."""

    def __init__(
        self,
        built: storm.BuiltModel,
        structure: storm.ModelArrays,
        done: np.ndarray,
        substeps: tuple[str, ...],
        *,
        command: str,
    ) -> None:
        self.built = built
        self.names = list(built.parameters)
        self.command = command  # for messages: "twinguard monitor"
        ex = structure
        self.matrix: sp.csr_matrix = ex.matrix
        self.groups = ex.groups
        S = ex.n_states
        actions = [ex.action_of(c) for c in range(ex.matrix.shape[0])]
        sub = np.array([a is None or a in substeps for a in actions], dtype=bool)
        one = np.diff(self.groups) == 1
        first = np.minimum(self.groups[:-1], max(0, len(sub) - 1))
        self.intermediate: np.ndarray = one & (sub[first] if len(sub) else np.zeros(S, bool)) & ~done
        self.done = done
        self.functions: storm.EntryFunctions | None = built.functions() if self.names else None
        self.factors: list[Factors | None] = (
            [factor(p) if p is not None else None for p in self.functions.functions] if self.functions else []
        )
        self.merged: dict[tuple[int, int], Factors] = {}
        self._check()

    # -- the checks at start -------------------------------------------------------------------------
    def _owner(self) -> np.ndarray:
        state_of = np.repeat(np.arange(len(self.groups) - 1), np.diff(self.groups))
        return state_of[np.repeat(np.arange(self.matrix.shape[0]), np.diff(self.matrix.indptr))]

    def _check(self) -> None:
        M, S = self.matrix, len(self.groups) - 1
        owner = self._owner()
        live = ~self.done[owner]  # entries of states a step leaves (decision or sub-step)
        if self.functions is not None:
            bad = np.array([f is None for f in self.factors], dtype=bool)
            hits = np.flatnonzero(live & bad[self.functions.klass])
            if len(hits):
                self._refuse_entry(self.functions, int(hits[0]), len(hits))
            shrink = np.array([f is not None and shrinking(f) is not None for f in self.factors], dtype=bool)
            hits = np.flatnonzero(live & shrink[self.functions.klass])
            if len(hits):
                self._refuse_shrinking(self.functions, int(hits[0]), len(hits))
        # one entry per edge out of a sub-step state (its only choice): S x S, 1 per edge
        inter = self.intermediate
        idx = np.flatnonzero(inter)
        coo = M[self.groups[:-1][idx]].tocoo()
        N = sp.csr_matrix((np.ones(coo.nnz, np.int64), (idx[coo.row], coo.col)), shape=(S, S))
        # sub-step states that can loop: a step through them would not end after finitely many entries
        if len(idx):
            sub = N[idx][:, idx]
            n, _ = connected_components(sub, directed=True, connection="strong")
            if sub.diagonal().any() or n < len(idx):
                raise UsageError(
                    f"{self.command}: sub-steps of the model can loop (states where nothing is decided lead "
                    f"back to one another), so a step's probability is not a polynomial in the parameters",
                    hint=f"e.g. around {storm_state(self.built, int(idx[0]))}; make a choice of the loop a decision",
                )
        # steps that two or more paths reach: their probability is a sum, which must factor
        T = sp.csr_matrix(((M.data != 0).astype(np.int64), M.indices, M.indptr), shape=M.shape)
        T.eliminate_zeros()  # an edge per nonzero entry
        into = sp.diags(inter.astype(np.int64), dtype=np.int64)
        outof = sp.diags((~inter).astype(np.int64), dtype=np.int64)
        total = T @ outof
        cur = T @ into
        while cur.nnz:
            cur = (cur @ N).tocsr()
            total = total + cur @ outof
            cur = cur @ into
            cur.eliminate_zeros()
        total = total.tocoo()
        for choice, s_next in zip(total.row[total.data > 1], total.col[total.data > 1]):
            c, s2 = int(choice), int(s_next)
            merged = factor(self._sum(c, s2))
            if merged is None or shrinking(merged) is not None:
                self._refuse_sum(c, s2, shrinks=merged is not None)
            self.merged[(c, s2)] = merged

    def _refuse_entry(self, functions: storm.EntryFunctions, e: int, count: int) -> NoReturn:
        row = int(np.searchsorted(self.matrix.indptr, e, side="right") - 1)
        col = int(self.matrix.indices[e])
        k = int(functions.klass[e])
        p = functions.functions[k]
        shown = p.text(self.names) if p is not None else functions.texts[k]
        o = storm.origin(self.built, row, col)
        where = _where(o)
        raise UsageError(
            f"{self.command}: the transition {where} has probability {shown}, which is not of the form "
            f"c * q^k * (1-q)^m in each parameter: an observed step cannot be learned from it by the Beta "
            f"update ({count} transition(s) of the model are so)",
            hint=_hint(o),
        )

    def _refuse_shrinking(self, functions: storm.EntryFunctions, e: int, count: int) -> NoReturn:
        row = int(np.searchsorted(self.matrix.indptr, e, side="right") - 1)
        col = int(self.matrix.indices[e])
        f = self.factors[int(functions.klass[e])]
        assert f is not None  # only factored entries are checked for shrinking factors
        i, g = shrinking(f) or (0, Fraction(1))
        o = storm.origin(self.built, row, col)
        raise UsageError(
            f"{self.command}: the transition {_where(o)} has probability {f.polynomial().text(self.names)}, "
            f"a failure factor 1 - g*{self.names[i]} with g = {float(g):g} < 1: counted as g failures "
            f"(the growth approximation) it would under-count the failure, so the estimates would be "
            f"below the exact posterior's ({count} transition(s) of the model are so)",
            hint=_hint(o, "make g*q a parameter of its own, or write the factor with g >= 1"),
        )

    def _refuse_sum(self, choice: int, s_next: int, *, shrinks: bool = False) -> NoReturn:
        o = storm.origin(self.built, choice, s_next)
        o["successor"] = storm_state(self.built, s_next, raw=True)
        why = (
            "which factors with a failure factor 1 - g*q, g < 1: counted as g failures it would under-count "
            "the failure (estimates below the exact posterior's)"
            if shrinks
            else "which does not factor into c * q^k * (1-q)^m: it cannot be learned from by the Beta update"
        )
        raise UsageError(
            f"{self.command}: the step {_where(o)} is reached along several paths (updates or sub-steps) "
            f"whose probabilities add up to {self._sum(choice, s_next).text(self.names)}, {why}",
            hint=_hint(o),
        )

    # -- paths and their probabilities --------------------------------------------------------------
    def paths(self, choice: int, s_next: int) -> list[list[int]]:
        """The entries of every path from ``choice`` to ``s_next`` through sub-step states."""
        M = self.matrix
        out: list[list[int]] = []
        stack: list[tuple[int, list[int]]] = [(choice, [])]
        while stack:
            row, path = stack.pop()
            for e in range(M.indptr[row], M.indptr[row + 1]):
                nxt = int(M.indices[e])
                if self.intermediate[nxt]:
                    stack.append((int(self.groups[nxt]), path + [e]))
                elif nxt == s_next:
                    out.append(path + [e])
        return sorted(out)

    def entry(self, e: int) -> Polynomial:
        n = len(self.names)
        if self.functions is None:
            return Polynomial.constant(n, Fraction(repr(float(self.matrix.data[e]))))
        p = self.functions.of(e)
        assert p is not None  # checked at start
        return p

    def _sum(self, choice: int, s_next: int) -> Polynomial:
        total = Polynomial.constant(len(self.names), 0)
        for path in self.paths(choice, s_next):
            prod = Polynomial.constant(len(self.names), 1)
            for e in path:
                prod = prod * self.entry(e)
            total = total + prod
        return total

    def probability(self, choice: int, s_next: int) -> Polynomial:
        """The step's exact probability as a polynomial in the parameters."""
        return self._sum(choice, s_next)

    # -- what a step teaches --------------------------------------------------------------------------
    def trials(self, choice: int, s_next: int) -> list[Trial]:
        """The Bernoulli trials of the step (choice, s_next), in order (module docstring)."""
        functions = self.functions
        if functions is None:  # a model without parameters: nothing to learn
            return []
        merged = self.merged.get((choice, s_next))
        if merged is not None:
            return _trials_of(merged, self.names, single=False)
        paths = self.paths(choice, s_next)
        if not paths:
            raise UsageError(f"{self.command}: {storm_state(self.built, s_next)} is not an outcome of that choice")
        out: list[Trial] = []
        for e in paths[0]:
            f = self.factors[int(functions.klass[e])]
            assert f is not None  # checked at start
            out += _trials_of(f, self.names, single=True)
        return out

    @property
    def stochastic(self) -> bool:
        """Is the model a distribution at every valuation inside the parameters' admissible ranges?
        Yes where every entry factors (c > 0, so no entry is negative) and no failure factor
        1 - g*q goes below 0 in its parameter's range: the rows sum to 1 as polynomials (Storm's
        parametric build checks that), so every entry then lies in [0, 1]."""
        if self.functions is None or any(f is None for f in self.factors):
            return False
        for i, n in enumerate(self.names):
            g = max((f.factors[i] for f in self.factors if f is not None and f.failures[i]), default=Fraction(1))
            if g * Fraction(self.built.ranges.get(n, (0, 1))[1]) > 1:
                return False
        return True

    def rules(self) -> dict[str, str]:
        """Per parameter, how its observations are learned: conjugate, the approximation (some step
        has a factor 1 - g*q with g != 1), or not learned (no transition depends on it)."""
        out = {n: UNLEARNED for n in self.names}
        owner = self._owner()
        live = ~self.done[owner]
        used = np.unique(self.functions.klass[live]) if self.functions is not None else np.zeros(0, np.int64)
        every = [self.factors[int(k)] for k in used] + list(self.merged.values())
        for f in every:
            if f is None:
                continue
            for i, n in enumerate(self.names):
                if f.successes[i] or f.failures[i]:
                    if f.failures[i] and f.factors[i] != 1:
                        out[n] = APPROXIMATE
                    elif out[n] == UNLEARNED:
                        out[n] = CONJUGATE
        return out


def _trials_of(f: Factors, names: list[str], *, single: bool) -> list[Trial]:
    """An entry's (or a sum's) factors as trials: per parameter, its successes, then its failures.
    A success's factor is the constant of an entry that is ``g * q`` alone."""
    alone = single and sum(f.successes) == 1 and not any(f.failures)
    out: list[Trial] = []
    for i, n in enumerate(names):
        g = float(f.constant) if alone else 1.0
        out += [Trial(n, 1, g)] * f.successes[i]
        out += [Trial(n, 0, float(f.factors[i]))] * f.failures[i]
    return out


def storm_state(built: storm.BuiltModel, s: int, raw: bool = False) -> Any:
    v = built.valuation_of(s)
    return v if raw else "(" + ", ".join(f"{k}={x}" for k, x in v.items()) + ")"


def _where(o: dict[str, Any]) -> str:
    show = lambda v: "(" + ", ".join(f"{k}={x}" for k, x in v.items()) + ")"
    action = f"[{o['action']}]" if o.get("action") else "[]"
    return f"from state {show(o['state'])} by {action} to {show(o['successor'])}"


def shrinking(f: Factors) -> tuple[int, Fraction] | None:
    """The first failure factor ``1 - g*q_i`` of ``f`` with g < 1, as (i, g); None if there is none.
    The growth approximation is conservative for g >= 1 only (module docstring)."""
    for i, (g, m) in enumerate(zip(f.factors, f.failures)):
        if m and g < 1:
            return i, g
    return None


def _hint(o: dict[str, Any], advice: str | None = None) -> str:
    parts = []
    if o.get("commands"):
        parts.append("command: " + "; ".join(o["commands"]))
    if o.get("updates"):
        parts.append("update(s) leading there: " + "; ".join(o["updates"]))
    parts.append(advice or "write each unknown probability as a product of q and 1-q factors (a sub-step per factor)")
    return " -- ".join(parts)
