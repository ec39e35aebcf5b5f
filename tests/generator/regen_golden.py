"""Regenerate the golden PRISM files (review the diff before committing)."""

from tests.generator.test_collision_scenario import GOLDEN_ENCOUNTERS, golden_encounter
from tests.generator.test_render import GOLDEN, GOLDEN_SCENARIOS, golden_scenario
from twinguard.generator import render_model

for names, make in ((GOLDEN_SCENARIOS, golden_scenario), (GOLDEN_ENCOUNTERS, golden_encounter)):
    for name in names:
        (GOLDEN / f"{name}.prism").write_text(render_model(make(name)))
        print("wrote", GOLDEN / f"{name}.prism")
