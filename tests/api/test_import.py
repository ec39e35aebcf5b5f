"""``import twinguard`` is quick and needs no Storm: the API loads on first use."""

from __future__ import annotations

import subprocess
import sys

import pytest

import twinguard
from tests.cli.test_without_storm import _no_storm_env


def _python(code: str, env=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)


def test_import_loads_no_storm_and_a_scenario_needs_none(tmp_path):
    r = _python(
        "import sys, twinguard\n"
        "print(sorted(m for m in ('stormpy', 'twinguard.verifier.api', 'numpy') if m in sys.modules))\n"
        "twinguard.verify\n"
        "print('stormpy' in sys.modules)\n"
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.split("\n")[:2] == ["[]", "True"]  # nothing heavy until a name of the API is used
    # where stormpy cannot be imported at all, a scenario still loads
    r = _python("import twinguard\nprint(twinguard.load_scenario('uav_delivery').name)\n", env=_no_storm_env(tmp_path))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "uav_delivery"


def test_the_public_names_are_the_lazy_ones():
    assert set(twinguard.__all__) == {"__version__", *twinguard._API}
    assert dir(twinguard) == sorted(twinguard.__all__)
    for name in twinguard._API:  # each resolves, to the object its module defines
        assert getattr(twinguard, name) is getattr(sys.modules[twinguard._API[name]], name)
    assert twinguard.verify.__module__ == "twinguard.verifier.api.verify"
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        twinguard.nope  # noqa: B018
