"""Regenerate the golden PRISM files (review the diff before committing)."""

from generator import render_model
from tests.generator.test_render import GOLDEN, GOLDEN_SCENARIOS, golden_scenario

for name in GOLDEN_SCENARIOS:
    (GOLDEN / f"{name}.prism").write_text(render_model(golden_scenario(name)))
    print("wrote", GOLDEN / f"{name}.prism")
