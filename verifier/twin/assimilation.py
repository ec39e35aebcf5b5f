"""The digital twin inside the monitor loop (``--sensing strain``): the wing's strain gauges are
simulated at the physical damage, the digital state is estimated by the regularised inverse
problem, filtered through the dynamic network, and the filtered state drives the plan.

Counting Bernoulli trials from an uncertain state. The panels' true levels are not observed, only
noisy estimates. With the filtered belief b_{t-1}, the manoeuvre's rate q (the posterior mean of
its class) and the new estimate o_t, the two-slice posterior
p(D_{t-1} = d, D_t = d' | o_1..o_t) ∝ b_{t-1}(d) T_q(d, d') C[o_t, d'] gives, per panel i,

    E[y_i] = p(panel i advanced in this step | o_1..o_t)
    w_i    = p(panel i was below the failure level before the step | o_1..o_t)

and the posterior of the flown class takes them as fractional counts: Be(a + E[y_i], b + w_i - E[y_i]),
panel 1 first. This is the expected-count (one EM step) approximation of the exact posterior, a
mixture over every possible damage path; with exact observations (C = identity) it is the exact
conjugate update. A state-dependent class (bands of levels, or a known growth) splits the counts
by the level each panel was at before the step (the two-slice posterior's marginals), and each
band's parameter takes the counts of its levels. The plan uses the filtered belief's most probable
damage levels (its MAP) below
the failure level; position and deliveries are known exactly.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from twinguard.verifier.core.errors import ScenarioError, UsageError

from .confusion import confusion_matrix
from .network import expected_level_trials, expected_trials, state_index
from .sensors import SensorModel

if TYPE_CHECKING:
    from twinguard.generator import Scenario

__all__ = ["sensor_model_for", "StrainTwin"]


def sensor_model_for(scenario: Scenario) -> SensorModel:
    """The scenario's [sensors] table as a SensorModel (levels = failure level + 1 by default)."""
    fields = dict(scenario.sensors)
    fields.setdefault("levels", scenario.damage.failure_level + 1)
    try:
        model = SensorModel.from_mapping(fields)
    except UsageError as e:
        key = e.field or next((k for k in scenario.sensors if k in e.message), None)
        line = scenario.sensors_lines.get(key) if key else None
        raise ScenarioError(
            e.message, file=scenario.path, line=line, field=f"sensors.{key}" if key else "sensors", hint=e.hint
        ) from None
    if model.levels != scenario.damage.failure_level + 1:
        raise ScenarioError(
            f"the sensors resolve {model.levels} damage levels but the model has "
            f"{scenario.damage.failure_level + 1} (0..{scenario.damage.failure_level})",
            file=scenario.path,
            line=scenario.sensors_lines.get("levels"),
            field="sensors.levels",
            hint="drop sensors.levels or set it to failure_level + 1",
        )
    return model


class StrainTwin:
    """Sensor simulation, estimation and filtering for one mission.

    The confusion matrix comes from ``cache_dir`` (default: twinguard's cache folder,
    :func:`twinguard.verifier.core.runs.cache_dir`), built there on first use; the belief starts certain at
    the scenario's initial damage (the wing is calibrated at t = 0)."""

    def __init__(
        self,
        scenario: Scenario,
        cache_dir: str | os.PathLike | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> None:
        self.sensor = sensor_model_for(scenario)
        self.levels = self.sensor.levels
        self.confusion = confusion_matrix(self.sensor, cache_dir, progress=progress)
        self.C = self.confusion.likelihood()
        i1, i2 = scenario.damage.initial
        self.belief = np.zeros(self.levels * self.levels)
        self.belief[state_index(i1, i2, self.levels)] = 1.0

    def sense(self, levels: tuple[int, int], rng: np.random.Generator) -> tuple[int, int]:
        """Noisy strains at the physical damage levels, then the inverse problem's estimate."""
        theta = np.array(levels, dtype=float) * self.sensor.level_step
        i1, i2 = self.sensor.estimate(self.sensor.simulate(theta, rng))
        return int(i1), int(i2)

    def assimilate(self, parameter: str, q: float, estimate: tuple[int, int]) -> dict:
        """Filter one step; the expected trials of the flown class and the new belief's summary."""
        o = state_index(estimate[0], estimate[1], self.levels)
        et = expected_trials(self.belief, parameter, float(q), self.C, o)
        self.belief = et.posterior
        return {
            "successes": [float(v) for v in et.successes],
            "weights": [float(v) for v in et.trials],
            **self._summary(),
        }

    def assimilate_levels(self, rates: ArrayLike, estimate: tuple[int, int]) -> dict:
        """Filter one step of a state-dependent class (``rates[z]``: its probability at level z); the
        expected trials per panel and level before the step (arrays 2 x levels-1) and the summary."""
        o = state_index(estimate[0], estimate[1], self.levels)
        et = expected_level_trials(self.belief, rates, self.C, o)
        self.belief = et.posterior
        return {"successes": et.successes, "weights": et.trials, **self._summary()}

    def _summary(self) -> dict:
        grid = self.belief.reshape(self.levels, self.levels)
        mean = [float(grid.sum(axis=1) @ np.arange(self.levels)), float(grid.sum(axis=0) @ np.arange(self.levels))]
        safe = grid[: self.levels - 1, : self.levels - 1]
        i1, i2 = np.unravel_index(int(np.argmax(safe)), safe.shape)
        return {"mean": mean, "map": (int(i1), int(i2))}
