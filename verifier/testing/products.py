"""Small parametric MDPs whose every transition probability is a product of factors ``q`` and
``1 - q`` of distinct parameters (:class:`ProductMDP`), as PRISM text: the models whose observed
steps the monitor learns by the exact conjugate update (issue 25). Drawn by
:func:`twinguard.testing.product_mdps`; plain data, no Hypothesis needed to use one."""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

__all__ = ["Branch", "ProductAction", "ProductMDP"]


@dataclass(frozen=True)
class Branch:
    """One outcome of an action: its success (1) or failure (0) of each of the action's
    parameters, in the action's order, and the state it leads to."""

    outcome: tuple[int, ...]
    successor: int


@dataclass(frozen=True)
class ProductAction:
    """An action of a state: its parameters (the factors of every branch), cost and branches (one
    per outcome vector, each to its own successor)."""

    name: str
    parameters: tuple[str, ...]
    cost: int
    branches: tuple[Branch, ...]

    def probability_text(self, b: Branch) -> str:
        if not self.parameters:
            return "1"
        return "*".join(p if y else f"(1-{p})" for p, y in zip(self.parameters, b.outcome))


@dataclass(frozen=True)
class ProductMDP:
    """States ``s = 0..n-1`` decide, ``s = n`` is the goal, ``s = n + 1`` the crash; ``actions[s]``
    are the actions of state s. Every parameter named is used by some action."""

    n: int
    actions: tuple[tuple[ProductAction, ...], ...]

    @property
    def parameters(self) -> tuple[str, ...]:
        seen: dict[str, None] = {}
        for acts in self.actions:
            for a in acts:
                seen.update(dict.fromkeys(a.parameters))
        return tuple(seen)

    @staticmethod
    def outcomes(k: int) -> list[tuple[int, ...]]:
        """Every outcome vector of ``k`` parameters, in a fixed order."""
        return [tuple(v) for v in product((0, 1), repeat=k)]

    def prism(self) -> str:
        """The model as PRISM text (variable ``s``; labels goal, crash, done; reward cost)."""
        n = self.n
        lines = ["mdp", ""]
        lines += [f"const double {p};" for p in self.parameters]
        lines += ["", "module m", f"  s : [0..{n + 1}] init 0;"]
        for s, acts in enumerate(self.actions):
            for a in acts:
                rhs = " + ".join(f"{a.probability_text(b)} : (s'={b.successor})" for b in a.branches)
                lines.append(f"  [{a.name}] s={s} -> {rhs};")
        lines += [f"  [stop] s>={n} -> true;", "endmodule", "", 'rewards "cost"']
        costs = {a.name: a.cost for acts in self.actions for a in acts}
        lines += [f"  [{name}] s<{n} : {c};" for name, c in sorted(costs.items())]
        lines += ["endrewards", "", f'label "goal" = s={n};', f'label "crash" = s={n + 1};']
        lines += [f'label "done" = s>={n};', ""]
        return "\n".join(lines)
