"""The parametric MDP as arrays that numpy instantiates in a millisecond.

In twinguard's templates every transition probability and every reward is affine in at most one
parameter (q, 1 - q, c * q, a constant: the wing-damage macro resolves the two panels in separate
sub-steps for that). Probing Storm's instantiator at a few points (inside each parameter's
admissible range: storm._ranges) recovers, per entry, a constant,
a coefficient and the parameter it depends on; a further point checks the affine form exactly. Then
the instantiated matrix at any q is ``const + coef * q[param]``: no Storm call, no export.

A hand-written model may have entries that depend on several parameters (``q_a*(1 - q_b)``) or on
one non-linearly: those entries are *polynomial entries*, evaluated from their exact functions
(Storm's, :meth:`BuiltModel.functions`) -- in product form ``c * prod q^k (1 - g q)^m`` where they
factor, which keeps the rounding to a few units in the last place -- and their affine part is zero.
:meth:`AffineModel.function_values` evaluates them vectorised with a rigorous bound of each one's
error against the exact rational value, which the certified solves count
(twinguard.verifier.planning.policy_iteration).
The rewards must be affine in one parameter each.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import scipy.sparse as sp

from twinguard.verifier import storm
from twinguard.verifier.core import contract
from twinguard.verifier.core.polynomials import Factors, Polynomial, factor
from twinguard.verifier.core.tolerances import AFFINE_ULPS, POLYNOMIAL_ULPS

from .spec import Spec

# where the model is probed, as fractions of each parameter's probe scale (storm._ranges: inside
# its admissible range, exact in binary, so the coefficients come out exact; 0.5, 0.25 and 0.3125 +
# 0.0625 i for a parameter whose range ends at 1)
BASE, PROBE, CHECK, CHECK_STEP = 1.0, 0.5, 0.625, 0.125


class NotAffine(ValueError):
    """The model's entries are not affine in one parameter each (the engine needs that)."""


def _split(
    base: np.ndarray, probes: list[np.ndarray], at: np.ndarray, moved: np.ndarray, *, several: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(const, coef, param) from the entries at the base point (parameter k at ``at[k]``) and with
    one parameter moved each (to ``moved[k]``). An entry that depends on two parameters is an
    error, or (``several``) gets param -2: a polynomial entry."""
    deltas = (
        np.stack([(base - p) / (at[k] - moved[k]) for k, p in enumerate(probes)])
        if probes
        else np.zeros((0, base.size))
    )
    depends = deltas != 0.0
    multi = depends.sum(axis=0) > 1
    if multi.any() and not several:
        raise NotAffine("an entry depends on two parameters")
    param = np.where(depends.any(axis=0), depends.argmax(axis=0), -1).astype(np.int64)
    param[multi] = -2
    coef = np.where(param >= 0, deltas[np.maximum(param, 0), np.arange(base.size)] if probes else 0.0, 0.0)
    return base - coef * np.append(at, 0.0)[np.maximum(param, -1)], coef, param


@dataclass
class AffineModel:
    """CSR pattern, per-entry affine data, per-choice affine costs, labels and actions."""

    parameters: list[str]
    groups: np.ndarray  # int64[S+1]
    indptr: np.ndarray
    indices: np.ndarray
    const: np.ndarray  # float64[nnz]
    coef: np.ndarray
    param: np.ndarray  # int64[nnz], -1: constant
    cost: tuple  # (const, coef, param) per choice
    steps: tuple | None  # the same for the "steps" reward, if the model has it
    goal: np.ndarray
    crash: np.ndarray
    done: np.ndarray
    state_of: np.ndarray  # int64[choices]
    # polynomial entries (module docstring): their indices, each one's function (an index into
    # ``functions``); none in twinguard's templates
    poly_entries: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    poly_function: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    functions: tuple[Polynomial, ...] = ()
    factored: tuple[Factors | None, ...] = ()  # each function's factors (None: it does not factor)

    @property
    def multilinear(self) -> bool:
        """No parameter with an exponent above 1 in any entry (the robust planner's corners)."""
        return all(f.multilinear for f in self.functions)

    @property
    def has_polynomials(self) -> bool:
        return len(self.poly_entries) > 0

    @property
    def n_states(self) -> int:
        return len(self.groups) - 1

    @classmethod
    def of(cls, built, spec: Spec | None = None) -> AffineModel:
        spec = spec or Spec()
        names = list(built.parameters)
        rewards = (spec.reward, contract.STEPS) if built.program.has_reward_model(contract.STEPS) else (spec.reward,)
        labels = tuple(dict.fromkeys(spec.labels))

        def export(point):
            return storm.export_arrays(built.instantiate(point, keep_structure=True), rewards=rewards, labels=labels)

        at, moved = built.probe(BASE), built.probe(PROBE)
        base = export(at)
        probes = [export({**at, k: moved[k]}) for k in names]
        points = np.array([at[n] for n in names]), np.array([moved[n] for n in names])
        for p in probes:
            if not (
                np.array_equal(p.matrix.indices, base.matrix.indices)
                and np.array_equal(p.matrix.indptr, base.matrix.indptr)
            ):
                raise NotAffine("the structure changes with the parameters")
        const, coef, param = _split(base.matrix.data, [p.matrix.data for p in probes], *points, several=True)
        rew = {r: _split(base.rewards[r], [p.rewards[r] for p in probes], *points) for r in rewards}
        goal, crash = base.labels[spec.goal], base.labels[spec.crash]
        done = (base.labels[spec.done] if spec.done else np.zeros_like(goal)) | goal | crash
        q = built.probe({n: CHECK + CHECK_STEP * (i % 3) for i, n in enumerate(names)})
        check = export(q)
        values = np.array([q[n] for n in names] + [0.0])
        off = (
            np.abs(const + coef * values[np.maximum(param, -1)] - check.matrix.data) > AFFINE_ULPS * np.finfo(float).eps
        )
        poly = np.flatnonzero((param == -2) | off)  # on several parameters, or not affine in one
        extra: dict = {}
        if len(poly):
            extra = _polynomial_entries(built, poly)
            const[poly], coef[poly], param[poly] = 0.0, 0.0, -1
        m = cls(
            parameters=names,
            groups=base.groups,
            indptr=base.matrix.indptr,
            indices=base.matrix.indices,
            const=const,
            coef=coef,
            param=param,
            cost=rew[spec.reward],
            steps=rew.get(contract.STEPS),
            goal=goal,
            crash=crash,
            done=done,
            state_of=base.state_of_choice,
            **extra,
        )
        tol = (POLYNOMIAL_ULPS if len(poly) else AFFINE_ULPS) * np.finfo(float).eps
        if np.abs(m.matrix(q).data - check.matrix.data).max(initial=0.0) > tol or np.abs(
            m.costs(q) - check.rewards[spec.reward]
        ).max(initial=0.0) > 1e-9 * max(1.0, np.abs(m.cost[0]).max()):
            raise NotAffine("the entries are not affine in the parameters")
        return m

    def _at(self, affine: tuple, q: dict[str, float]) -> np.ndarray:
        const, coef, param = affine
        values = np.array([float(q[n]) for n in self.parameters] + [0.0])
        return const + coef * values[param]

    def matrix(self, q: dict[str, float]) -> sp.csr_matrix:
        """The instantiated choice x state matrix at q (a model numbered like the parametric one)."""
        data = self._at((self.const, self.coef, self.param), q)
        if self.has_polynomials:
            data[self.poly_entries] = self._function_values(q)[self.poly_function]
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(len(self.indptr) - 1, self.n_states))

    def entry_values(self, q: dict[str, float], entries: np.ndarray) -> np.ndarray:
        """The instantiated values at q of the given entries (indices into the matrix's data)."""
        return self.entry_values_and_errors(q, entries)[0]

    def entry_values_and_errors(self, q: dict[str, float], entries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The same, and each polynomial entry's error bound (0 for the affine ones): the larger of
        its rigorous bound against the exact value and :data:`POLYNOMIAL_ULPS` epsilons of it."""
        values = np.array([float(q[n]) for n in self.parameters] + [0.0])
        data = self.const[entries] + self.coef[entries] * values[self.param[entries]]
        errors = np.zeros(len(data))
        if self.has_polynomials:
            slot = np.full(len(self.const), -1, dtype=np.int64)
            slot[self.poly_entries] = self.poly_function
            mine = slot[entries]
            hit = mine >= 0
            if hit.any():
                used, at = np.unique(mine[hit], return_inverse=True)
                fv, ferr = self.function_values(values[:-1], used)
                data[hit] = fv[at]
                errors[hit] = np.maximum(ferr, POLYNOMIAL_ULPS * np.finfo(float).eps * np.abs(fv))[at]
        return data, errors

    def _function_values(self, q: dict[str, float]) -> np.ndarray:
        return self.function_values(np.array([float(q[n]) for n in self.parameters]))[0]

    def function_values(self, values: np.ndarray, which: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The polynomial functions (all, or those of the indices ``which``) at ``values`` (one
        per parameter, in the model's order), and for each a rigorous bound of its distance to
        the exact (rational) value at those doubles: :func:`_factored_values` for the functions
        that factor (vectorised), term by term for the others."""
        idx = np.arange(len(self.functions)) if which is None else np.asarray(which, dtype=np.int64)
        out, err = np.zeros(len(idx)), np.zeros(len(idx))
        table = self._table()
        fac = table.factored[idx]
        if fac.any():
            out[fac], err[fac] = _factored_values(table, idx[fac], values)
        for i in np.flatnonzero(~fac):
            out[i], err[i] = _term_values(self.functions[int(idx[i])], values)
        return out, err

    def _table(self) -> _Table:
        """The factored functions as arrays (made on first use)."""
        got = self.__dict__.get("_table_")
        if got is None:
            got = self.__dict__["_table_"] = _Table.of(self.factored, len(self.parameters))
        return got

    def entry_range(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each entry's least and greatest value over the box [lo, hi] (one end per parameter): an
        affine entry's at the box's ends, a polynomial entry's over the box's corners (exact for a
        multilinear one: its extremes lie at corners)."""
        a = self.const + self.coef * np.append(lo, 0.0)[self.param]
        c = self.const + self.coef * np.append(hi, 0.0)[self.param]
        low, high = np.minimum(a, c), np.maximum(a, c)
        if self.has_polynomials:
            corners = np.array(np.meshgrid(*[[x, y] for x, y in zip(lo, hi)], indexing="ij")).reshape(len(lo), -1).T
            vals = np.array([self.function_values(np.asarray(v, dtype=np.float64))[0] for v in corners])
            low[self.poly_entries] = vals.min(axis=0)[self.poly_function]
            high[self.poly_entries] = vals.max(axis=0)[self.poly_function]
        return low, high

    def costs(self, q: dict[str, float], rows: np.ndarray | None = None) -> np.ndarray:
        """The cost reward per choice at q (only of ``rows``, in their order, where given)."""
        if rows is None:
            return self._at(self.cost, q)
        const, coef, param = self.cost
        return self._at((const[rows], coef[rows], param[rows]), q)

    def step_counts(self, q: dict[str, float]) -> np.ndarray:
        """The "steps" reward per choice at q (a ValueError for a model without it)."""
        if self.steps is None:
            raise ValueError('the model has no "steps" reward')
        return self._at(self.steps, q)


def _polynomial_entries(built, entries: np.ndarray) -> dict:
    """The exact functions of the polynomial entries (module docstring), as AffineModel fields."""
    fns = built.functions()
    klass = fns.klass[entries]
    used, inverse = np.unique(klass, return_inverse=True)
    functions = []
    for k in used:
        p = fns.functions[int(k)]
        if p is None:
            raise NotAffine(f"an entry's probability {fns.texts[int(k)]} is not a polynomial in the parameters")
        functions.append(p)
    return {
        "poly_entries": np.asarray(entries, dtype=np.int64),
        "poly_function": inverse.ravel().astype(np.int64),
        "functions": tuple(functions),
        "factored": tuple(factor(p) for p in functions),
    }


U = np.finfo(float).eps / 2  # the unit roundoff: |fl(x op y) - x op y| <= U |fl(x op y)| (1 + U)
TINY = np.finfo(float).tiny  # more than an underflowed product's error


@dataclass(frozen=True)
class _Table:
    """The factored functions ``c * prod q^k (1 - g q)^m`` as arrays: per function its constant
    (a double, and its rounding), per function and parameter k, m and g (a double, its rounding);
    ``factored`` marks the functions that factor (the others' rows are unused)."""

    factored: np.ndarray  # bool[F]
    constant: np.ndarray  # float64[F]
    constant_err: np.ndarray  # float64[F]: |c - fl(c)|
    k: np.ndarray  # int64[F, P]
    m: np.ndarray
    g: np.ndarray  # float64[F, P]
    g_err: np.ndarray  # float64[F, P]: |g - fl(g)|

    @classmethod
    def of(cls, factored: tuple[Factors | None, ...], n: int) -> _Table:
        F = len(factored)
        t = cls(
            factored=np.array([f is not None for f in factored], dtype=bool),
            constant=np.zeros(F),
            constant_err=np.zeros(F),
            k=np.zeros((F, n), dtype=np.int64),
            m=np.zeros((F, n), dtype=np.int64),
            g=np.ones((F, n)),
            g_err=np.zeros((F, n)),
        )
        for i, f in enumerate(factored):
            if f is None:
                continue
            t.constant[i] = float(f.constant)
            t.constant_err[i] = float(abs(Fraction(t.constant[i]) - f.constant))
            t.k[i], t.m[i] = f.successes, f.failures
            for j, g in enumerate(f.factors):
                t.g[i, j] = float(g)
                t.g_err[i, j] = float(abs(Fraction(t.g[i, j]) - g))
        return t


def _factored_values(table: _Table, idx: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The factored functions ``idx`` at ``values``, vectorised over the functions: c, times each
    q by repeated multiplication, times each factor 1 - g q as often as its failures; and a
    running bound of each one's error against the exact value at those doubles (q exact): a
    product of x (error ex) and y (error ey) adds |x| ey + |y| ex + ex ey and its own rounding;
    the factor 1 - g q carries the rounding of g, of g q (none for g = 1) and of the difference;
    TINY per operation covers underflow."""
    out = table.constant[idx].copy()
    err = table.constant_err[idx].copy()
    for j, v in enumerate(np.asarray(values, dtype=np.float64)):
        k, m = table.k[idx, j], table.m[idx, j]
        for e in range(int(k.max(initial=0))):
            hit = k > e
            new = out * v
            err = np.where(hit, err * v + U * np.abs(new) + TINY, err)
            out = np.where(hit, new, out)
        if not m.any():
            continue
        g, g_err = table.g[idx, j], table.g_err[idx, j]
        gq = g * v
        f = 1.0 - gq
        ef = g_err * v + np.where(g == 1.0, 0.0, U * np.abs(gq)) + U * np.abs(f) + TINY
        ef *= 1.0 + 4.0 * U  # the roundings of the bound's own sums (all terms non-negative)
        for e in range(int(m.max(initial=0))):
            hit = m > e
            new = out * f
            grown = err * np.abs(f) + np.abs(out) * ef + err * ef + U * np.abs(new) + TINY
            err = np.where(hit, grown, err)
            out = np.where(hit, new, out)
    return out, err * (1.0 + 16.0 * U)  # the bound's own roundings


def _term_values(p: Polynomial, values: np.ndarray) -> tuple[float, float]:
    """A function that does not factor, term by term (Polynomial.__call__), and a bound of its
    error: each term's roundings (its constant's, two per power and product) and the sum's (one
    per term), of the terms' sum of magnitudes."""
    vs = [float(v) for v in values]
    value = p(vs)
    degree = max((sum(mono) for mono in p.terms), default=0)
    size = 0.0
    for mono, c in p.terms.items():
        term = abs(float(c))
        for v, e in zip(vs, mono):
            term *= abs(v) ** e
        size += term
    n = 2 * degree + 1 + len(p.terms)  # a power's rounding counted twice (pow is within an ulp)
    return value, 1.01 * n * U * size * (1.0 + 2.0 * U) + n * TINY
