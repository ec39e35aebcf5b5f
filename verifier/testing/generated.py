"""Small parametric MDPs as data, written out as PRISM text: what :func:`parametric_mdps
<twinguard.verifier.testing.strategies.parametric_mdps>` draws, usable without Hypothesis.

The model has one variable ``s``: the states ``0 .. n-1`` decide, ``n`` is the goal and ``n+1`` the
crash (both absorbing through a ``[stop]`` self-loop, labelled ``"goal"``, ``"crash"`` and
``"done"``). Each choice of a state is an action ``a0``, ``a1``, ... with a cost (the ``"cost"``
reward) and a distribution that mixes two fixed distributions by one parameter ``p``:
``(1 - p) * low + p * high``. Every probability is then affine in ``p`` and the row is a
distribution for every ``p`` in [0, 1] -- exactly, as rationals -- so [0, 1] is every parameter's
admissible range. A choice without a parameter has ``low == high``."""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

from twinguard.verifier.core import contract
from twinguard.verifier.core.files import write_text

Distribution = tuple[tuple[int, Fraction], ...]  # (successor, probability), successors distinct


def _number(x: Fraction) -> str:
    return str(x.numerator) if x.denominator == 1 else f"{x.numerator}/{x.denominator}"


@dataclass(frozen=True)
class Choice:
    """One action of a state: its distribution at parameter value 0 (``low``) and 1 (``high``)."""

    action: str
    cost: int
    low: Distribution
    high: Distribution
    parameter: str | None = None

    def probability(self, successor: int) -> tuple[Fraction, Fraction]:
        """(the probability at p = 0, its coefficient of p)."""
        a = dict(self.low).get(successor, Fraction(0))
        b = dict(self.high).get(successor, Fraction(0)) if self.parameter else a
        return a, b - a

    @property
    def successors(self) -> list[int]:
        return sorted({t for t, _ in self.low} | ({t for t, _ in self.high} if self.parameter else set()))

    def expression(self, successor: int) -> str:
        """The PRISM text of the probability of moving to ``successor``."""
        const, coef = self.probability(successor)
        if not coef:
            return _number(const)
        term = f"{_number(abs(coef))}*{self.parameter}"
        if not const:
            return term
        return f"({_number(const)} {'+' if coef > 0 else '-'} {term})"


@dataclass(frozen=True)
class GeneratedMDP:
    """A small parametric MDP (module docstring); :attr:`text` is its PRISM program."""

    choices: tuple[tuple[Choice, ...], ...]  # per deciding state
    stopping: bool  # every choice moves to a higher state with positive probability

    @property
    def states(self) -> int:
        """The number of deciding states (goal and crash not counted)."""
        return len(self.choices)

    @property
    def goal(self) -> int:
        return self.states

    @property
    def crash(self) -> int:
        return self.states + 1

    @property
    def parameters(self) -> list[str]:
        """The parameters some probability depends on, in order of first use."""
        out: list[str] = []
        for cs in self.choices:
            for c in cs:
                if c.parameter and c.parameter not in out and any(c.probability(t)[1] for t in c.successors):
                    out.append(c.parameter)
        return out

    @property
    def admissible(self) -> dict[str, tuple[float, float]]:
        """Each parameter's range in which every row is a distribution: [0, 1]."""
        return {p: (0.0, 1.0) for p in self.parameters}

    @property
    def text(self) -> str:
        n = self.states
        lines = ["// twinguard.testing: a generated parametric MDP", "mdp", ""]
        lines += [f"const double {p};" for p in self.parameters]
        lines += ["", "module m", f"  s : [0..{n + 1}] init 0;"]
        for s, cs in enumerate(self.choices):
            for c in cs:
                parts = [f"{c.expression(t)}:(s'={t})" for t in c.successors if any(c.probability(t))]
                lines.append(f"  [{c.action}] s={s} -> {' + '.join(parts)};")
        lines += [f"  [{contract.STOP}] s>={n} -> true;", "endmodule", "", f'rewards "{contract.COST}"']
        for s, cs in enumerate(self.choices):
            lines += [f"  [{c.action}] s={s} : {c.cost};" for c in cs]  # a cost of 0 too: no empty block
        lines += ["endrewards", ""]
        lines += [
            f'label "{contract.GOAL}" = s={n};',
            f'label "{contract.CRASH}" = s={n + 1};',
            f'label "{contract.DONE}" = s>={n};',
        ]
        return "\n".join(lines) + "\n"

    def write(self, folder: str | Path, name: str = "generated") -> Path:
        """Write the program to ``folder/NAME.prism`` (atomically) and return the path."""
        path = Path(folder) / f"{name}.prism"
        write_text(path, self.text)
        return path
