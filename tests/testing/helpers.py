"""Shared by the tests of twinguard.testing: a small UAV-delivery scenario with a no-fly cell beside
the start, and Storm's own schedulers of a model written as twinguard.scheduler/1 files."""

from __future__ import annotations

from pathlib import Path

from tests.support import scenario_toml
from twinguard.generator import parse_scenario
from twinguard.testing import ReferenceModel, reference_model
from twinguard.verifier.planning import Checker
from twinguard.verifier.planning.schedulers import export

# a 3 x 2 grid: start (0, 0), target (2, 0), the no-fly cell (1, 0) between them (go round by y = 1)
DETOUR = scenario_toml(
    name="detour", width=3, height=2, start=(0, 0), targets=((2, 0),), no_fly=((1, 0),), failure_level=3
)


def detour() -> ReferenceModel:
    return reference_model(parse_scenario(DETOUR, "detour.toml"))


def storm_scheduler(model: ReferenceModel, q: dict[str, float], folder: Path, objective: str = "min_cost") -> Path:
    """Storm's min-cost (or max-safety) scheduler of the model at q, written as verify writes it."""
    built = model.built
    analysis = Checker(built.program).analyse(built.instantiate(q), 0.5)
    induced = analysis.induced if objective == "min_cost" else analysis.safest_induced
    path = folder / f"scheduler_{objective}.json"
    export(induced, built.program, built.variables, path, objective=objective)
    return path
