"""What "safe" and "cost" mean in a model: its labels and reward structure, and the formulas
twinguard checks with them."""

from __future__ import annotations

from dataclasses import dataclass

from twinguard.verifier.core import contract


@dataclass(frozen=True)
class Spec:
    """The labels of goal, crash and done, and the cost reward (the template contract's by default)."""

    goal: str = contract.GOAL
    crash: str = contract.CRASH
    reward: str = contract.COST
    done: str | None = contract.DONE  # a label for goal | crash; None: use the union of both

    @property
    def labels(self) -> tuple[str, ...]:
        return (self.goal, self.crash) + ((self.done,) if self.done else ())

    @property
    def safety(self) -> str:
        return f'!"{self.crash}" U "{self.goal}"'

    @property
    def finish(self) -> str:
        return f'F "{self.done}"' if self.done else f'F ("{self.goal}" | "{self.crash}")'

    @property
    def unsafe(self) -> str:
        """The complement of :attr:`safety` on a model where every path reaches goal or crash."""
        return f'!"{self.goal}" U ("{self.crash}" & !"{self.goal}")'

    @property
    def cost(self) -> str:
        return f'R{{"{self.reward}"}}'

    def formulas(self) -> dict[str, str]:
        return {
            "max_safety": f"Pmax=? [ {self.safety} ]",
            "min_cost": f"{self.cost}min=? [ {self.finish} ]",
            "dtmc_safety": f"P=? [ {self.safety} ]",
            "dtmc_cost": f"{self.cost}=? [ {self.finish} ]",
            "min_unsafe": f"Pmin=? [ {self.unsafe} ]",
            "dtmc_unsafe": f"P=? [ {self.unsafe} ]",
            "stops": f'P>=1 [ F ("{self.goal}" | "{self.crash}") ]',
            "surely_safe": f"Pmax>=1 [ {self.safety} ]",  # qualitative: decided on the graph
            "dtmc_surely_safe": f"P>=1 [ {self.safety} ]",
        }

    def without_done(self) -> Spec:
        return Spec(goal=self.goal, crash=self.crash, reward=self.reward, done=None)
