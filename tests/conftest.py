import os

from hypothesis import settings

# CI runs the property-based tests with a fixed derandomised search, so a landing never depends on
# luck; locally every run explores new examples (and replays failures from .hypothesis/).
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
