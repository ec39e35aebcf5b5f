"""Exact polynomials in a model's parameters, and the one factorisation the monitor learns from.

A parametric MDP's transition probabilities are rational functions of its parameters; twinguard's
templates and most hand-written models give polynomials with rational coefficients. A
:class:`Polynomial` holds one exactly (``Fraction`` coefficients, one exponent per parameter, in the
model's parameter order), multiplies and adds exactly, and evaluates in floating point.

:func:`factor` is the learning rule's test (twinguard.verifier.monitor.steps): is a probability of
the form

    c * prod_i q_i^k_i * (1 - g_i q_i)^m_i        (c > 0 constant, g_i > 0)

and with which ``k_i``, ``m_i`` and ``g_i``? With every ``g_i = 1`` it is the product of Bernoulli
factors whose observation is ``k_i`` successes and ``m_i`` failures of each ``q_i``: the Beta update
is exact (conjugate). A factor ``1 - g q`` with ``g != 1`` (a growth law's failure, ``1 - 3*q``) is
not conjugate; the monitor learns it by the documented approximation ``(1 - g q) ~ (1 - q)^g``.
Anything else (``1 - q1 - q2``, ``q + q^2``, a sum of such products that does not factor) is
``None``: refused, never learned in silence.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction

Monomial = tuple[int, ...]  # one exponent per parameter


@dataclass(frozen=True)
class Polynomial:
    """sum of ``coefficient * prod_i q_i^e_i`` over ``terms`` (monomial -> coefficient, no zero
    coefficient stored) in ``n`` parameters."""

    n: int
    terms: Mapping[Monomial, Fraction]

    @classmethod
    def of(cls, n: int, terms: Iterable[tuple[Monomial, Fraction]]) -> Polynomial:
        out: dict[Monomial, Fraction] = {}
        for mono, c in terms:
            if len(mono) != n:
                raise ValueError(f"a monomial of {len(mono)} exponents in a polynomial of {n} parameters")
            out[mono] = out.get(mono, Fraction(0)) + Fraction(c)
        return cls(n, {m: c for m, c in sorted(out.items()) if c != 0})

    @classmethod
    def constant(cls, n: int, c: Fraction | int) -> Polynomial:
        return cls.of(n, [((0,) * n, Fraction(c))])

    @classmethod
    def variable(cls, n: int, i: int) -> Polynomial:
        return cls.of(n, [(tuple(int(j == i) for j in range(n)), Fraction(1))])

    def __add__(self, other: Polynomial) -> Polynomial:
        return Polynomial.of(self.n, list(self.terms.items()) + list(other.terms.items()))

    def __sub__(self, other: Polynomial) -> Polynomial:
        return self + other.scaled(Fraction(-1))

    def __mul__(self, other: Polynomial) -> Polynomial:
        return Polynomial.of(
            self.n,
            [
                (tuple(a + b for a, b in zip(m1, m2)), c1 * c2)
                for m1, c1 in self.terms.items()
                for m2, c2 in other.terms.items()
            ],
        )

    def __pow__(self, k: int) -> Polynomial:
        out = Polynomial.constant(self.n, 1)
        for _ in range(k):
            out = out * self
        return out

    def scaled(self, c: Fraction) -> Polynomial:
        return Polynomial.of(self.n, [(m, v * c) for m, v in self.terms.items()])

    @property
    def is_zero(self) -> bool:
        return not self.terms

    @property
    def is_constant(self) -> bool:
        return all(not any(m) for m in self.terms)

    def variables(self) -> list[int]:
        """The parameters the polynomial depends on (their indices)."""
        return [i for i in range(self.n) if any(m[i] for m in self.terms)]

    def degree_in(self, i: int) -> int:
        return max((m[i] for m in self.terms), default=0)

    @property
    def multilinear(self) -> bool:
        """No parameter appears with an exponent above 1 (the robust planner's corner rule needs it)."""
        return all(e <= 1 for m in self.terms for e in m)

    def __call__(self, values: Sequence[float]) -> float:
        """The value at ``values`` (one per parameter), in floating point."""
        total = 0.0
        for mono, c in self.terms.items():
            term = float(c)
            for v, e in zip(values, mono):
                if e:
                    term *= float(v) ** e
            total += term
        return total

    def text(self, names: Sequence[str]) -> str:
        """A readable form, ``1 - 3*q`` or ``q_a*q_b``, with the parameters' names."""
        if not self.terms:
            return "0"
        parts = []
        for mono, c in sorted(self.terms.items(), key=lambda t: (sum(t[0]), tuple(-e for e in t[0]))):
            factors = [n if e == 1 else f"{n}^{e}" for n, e in zip(names, mono) if e]
            mag = abs(c)
            head = "" if factors and mag == 1 else _number(mag)
            body = "*".join(([head] if head else []) + factors)
            parts.append(("-" if c < 0 else "+", body))
        first_sign, first = parts[0]
        text = ("-" if first_sign == "-" else "") + first
        for sign, body in parts[1:]:
            text += f" {sign} {body}"
        return text


def _number(x: Fraction) -> str:
    if x.denominator == 1:
        return str(x.numerator)
    f = float(x)
    return repr(f) if Fraction(f) == x else f"{x.numerator}/{x.denominator}"


@dataclass(frozen=True)
class Factors:
    """``c * prod_i q_i^k_i * (1 - g_i q_i)^m_i``: the constant, and per parameter (by index) its
    successes ``k``, failures ``m`` and the failures' factor ``g`` (1: conjugate)."""

    constant: Fraction
    successes: tuple[int, ...]
    failures: tuple[int, ...]
    factors: tuple[Fraction, ...]

    @property
    def conjugate(self) -> bool:
        return all(g == 1 for g, m in zip(self.factors, self.failures) if m)

    def polynomial(self) -> Polynomial:
        n = len(self.successes)
        out = Polynomial.constant(n, self.constant)
        for i in range(n):
            q = Polynomial.variable(n, i)
            out = out * q ** self.successes[i]
            if self.failures[i]:
                out = out * (Polynomial.constant(n, 1) - q.scaled(self.factors[i])) ** self.failures[i]
        return out


def factor(p: Polynomial) -> Factors | None:
    """``p`` as ``c * prod_i q_i^k_i (1 - g_i q_i)^m_i`` with c > 0 and every g_i > 0, or None
    (module docstring). Exact: the candidate is read off the lowest and highest exponents and the
    coefficients next to the lowest monomial, then multiplied out and compared term by term."""
    if p.is_zero:
        return None
    n = p.n
    low = tuple(min(m[i] for m in p.terms) for i in range(n))
    high = tuple(max(m[i] for m in p.terms) for i in range(n))
    c = p.terms.get(low)
    if c is None or c <= 0:
        return None
    failures = tuple(h - k for h, k in zip(high, low))
    factors = []
    for i in range(n):
        if not failures[i]:
            factors.append(Fraction(1))
            continue
        next_to = tuple(e + (j == i) for j, e in enumerate(low))
        b = p.terms.get(next_to)
        if b is None:
            return None
        g = -b / (c * failures[i])  # the coefficient of q_i in (1 - g q_i)^m is -m g
        if g <= 0:
            return None
        factors.append(g)
    candidate = Factors(c, low, failures, tuple(factors))
    return candidate if candidate.polynomial() == p else None
