"""A Cluster is used inside its with-block; used outside it, it says so (it was an AttributeError
on None, found by the type checker). A local cluster starts quietly where another process holds
Dask's default port 8787."""

from __future__ import annotations

import socket
import warnings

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


def test_a_local_cluster_starts_without_a_port_warning_when_8787_is_taken() -> None:
    """Without a dashboard the scheduler's HTTP server still listens, and took 8787 unless told:
    with 8787 held by another program every campaign printed "Port 8787 is already in use"."""
    holder = socket.socket()
    holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        holder.bind(("0.0.0.0", 8787))
        holder.listen()
    except OSError:  # already held by someone else: the situation this test needs
        pass
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with Cluster(workers=1) as cluster:
                assert cluster.worker_count() == 1
    finally:
        holder.close()
    assert not [w for w in caught if "already in use" in str(w.message)], [str(w.message) for w in caught]
