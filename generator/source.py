"""What a mission is flown from: a scenario of twinguard's templates
(:class:`~twinguard.generator.Scenario`) or a user's parametric PRISM model with its settings
(:class:`~twinguard.generator.twin.Twin`). The monitor, campaigns and sweeps read either through
:class:`MissionSource`, the part the two share; what only a scenario has (its damage, manoeuvres,
damage laws, sensors) is read after narrowing to a :class:`~twinguard.generator.Scenario`."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

from ._fields import MonitorSettings, Parameter, VerifySettings

__all__ = ["MissionSource"]


class MissionSource(Protocol):
    """A mission's source: its identity, its parameters with their priors (and true values), its
    verification and monitor settings and the plain data reports show."""

    @property
    def name(self) -> str: ...

    @property
    def path(self) -> str:
        """The file it was read from ("" when the command line alone gave it)."""
        ...

    @property
    def model(self) -> str:
        """The model kind: a scenario's template name, or ``"prism"`` for a twin."""
        ...

    @property
    def parameters(self) -> Mapping[str, Parameter]:
        """The learned parameters, each with its prior (and true value, for a simulation)."""
        ...

    @property
    def verify(self) -> VerifySettings: ...

    @property
    def monitor(self) -> MonitorSettings: ...

    @property
    def failure_cost(self) -> float | None:
        """The cost of a crash (None: a twin whose reward does not say)."""
        ...

    def true_values(self) -> dict[str, float]:
        """The simulated asset's parameter values (those given one)."""
        ...

    def check_size(self, max_states: int) -> None:
        """Refuse, before any work, a model that may exceed ``max_states`` states."""
        ...

    def report_context(self) -> dict[str, Any]:
        """The plain data reports and the mission log's header keep of it."""
        ...
