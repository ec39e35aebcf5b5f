"""twinguard.generator: scenario files, sandboxed rendering of PRISM templates. Needs no stormpy
(it imports only :mod:`twinguard.verifier.core` of twinguard); everything that talks to Storm lives in
:mod:`twinguard.verifier.storm`."""

from . import collision, uav  # noqa: F401  (register the model validators)
from .properties import Settings, read_settings, render_properties, scenario_settings, settings_from_estimates
from .render import model_files, render_model, write_model, write_model_files
from .scenario import Scenario, bundled_scenarios, load_scenario, parse_scenario, prior_from_mode
from .source import MissionSource

__all__ = [
    "Scenario",
    "MissionSource",
    "load_scenario",
    "parse_scenario",
    "bundled_scenarios",
    "prior_from_mode",
    "render_model",
    "render_properties",
    "write_model",
    "model_files",
    "write_model_files",
    "Settings",
    "scenario_settings",
    "settings_from_estimates",
    "read_settings",
]
