"""The whole suite's settings: Hypothesis profiles, a cache folder of the session's own, the longer
time limits of the slow and fuzz campaigns, the fuzz outcomes gathered from every worker process
(pytest-xdist) into one table at the end, and Ctrl-C's default restored where the suite was
started with it ignored."""

import os
import shutil
import signal
import tempfile

import pytest
from hypothesis import settings

from tests.fuzz.outcomes import TALLY

# CI runs the property-based tests with a fixed derandomised search, so a landing never depends on
# luck; locally every run explores new examples (and replays failures from .hypothesis/).
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

# A suite started as a background job of a non-interactive shell (`pytest &` in a script) inherits
# SIGINT ignored, and so would every process the tests start (a child that installs no handler of
# its own then ignores the Ctrl-C a test sends it: a failure for a reason of the shell's). The tests
# start their processes as an interactive user's would be: Ctrl-C interrupts.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

CACHE_ENV = "TWINGUARD_CACHE"
# The per-test limit of pyproject's [tool.pytest.ini_options] `timeout` is for the default run; a
# slow or fuzz campaign runs a test for hours by design (tests/fuzz/conftest.py's faulthandler
# still ends a session that hangs).
CAMPAIGN_TIMEOUT = 4 * 3600
_TALLY_KEY = "twinguard_fuzz_tally"


def _is_worker(config) -> bool:
    return hasattr(config, "workerinput")


def pytest_configure(config):
    """Outside a worker (a worker inherits it): unless $TWINGUARD_CACHE is set, a fresh cache folder
    for the session, shared by its workers -- the tests never read or fill the user's
    ~/.cache/twinguard, and the sensors' confusion matrix is built once per session."""
    if not _is_worker(config) and not os.environ.get(CACHE_ENV):
        config._twinguard_cache = tempfile.mkdtemp(prefix="twinguard-test-cache-")
        os.environ[CACHE_ENV] = config._twinguard_cache


def pytest_unconfigure(config):
    folder = getattr(config, "_twinguard_cache", None)
    if folder:
        shutil.rmtree(folder, ignore_errors=True)
        os.environ.pop(CACHE_ENV, None)


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("timeout") is None and (
            item.get_closest_marker("slow") or item.get_closest_marker("fuzz")
        ):
            item.add_marker(pytest.mark.timeout(CAMPAIGN_TIMEOUT))


def pytest_sessionfinish(session):
    if _is_worker(session.config):
        session.config.workeroutput[_TALLY_KEY] = TALLY.export()


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    """A worker is done (pytest-xdist): its fuzz outcomes join the controller's table."""
    data = getattr(node, "workeroutput", {}).get(_TALLY_KEY)
    if data:
        TALLY.merge(data)


def pytest_terminal_summary(terminalreporter):
    if TALLY.total():
        terminalreporter.section("twinguard fuzz outcomes")
        for line in TALLY.lines():
            terminalreporter.write_line(line)
        if any(TALLY.findings.values()):
            from tests.fuzz.harness import FINDINGS_DIR

            terminalreporter.write_line(f"  reproducers: {FINDINGS_DIR}")
