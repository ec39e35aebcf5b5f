"""Shared by the API's tests: a small scenario (a 3x3 grid, seconds to verify and fly)."""

from __future__ import annotations

import pytest

from tests.support import write_scenario


@pytest.fixture(scope="session")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scenario")
    return write_scenario(folder, true_gen=0.05, true_agg=0.15, failure_cost=300, extra="[monitor]\nsteps = 8\n")
