"""A Cluster is used inside its with-block; used outside it, it says so (it was an AttributeError
on None, found by the type checker)."""

from __future__ import annotations

import pytest

from twinguard.verifier.campaign import Cluster, Progress
from twinguard.verifier.core.errors import UsageError


def test_a_cluster_not_started_says_how_to_start_it() -> None:
    cluster = Cluster(workers=1)  # not entered: no Dask cluster is started
    with pytest.raises(UsageError, match="the cluster is not started") as raised:
        cluster.worker_count()
    assert raised.value.exit_code == 2
    assert "with Cluster(...) as cluster" in str(raised.value)
    with pytest.raises(UsageError, match="the cluster is not started"):
        cluster.run([("seed0", None)], lambda key, job, result: None, Progress(total=1))  # no job runs: it stops first
