"""twinguard.verifier.campaign: campaigns and sweeps on a Dask cluster.

* :class:`Cluster` -- a Dask client on a ``LocalCluster`` of worker processes, or on an existing
  scheduler (``tcp://HOST:PORT``, workers started with ``dask scheduler`` / ``dask worker``);
* :func:`run_campaign` -- the missions (seeds) of one scenario, into one folder with campaign.json;
* :func:`run_sweep` -- the grid of campaigns over scenario fields (``--set KEY=V1,V2``), sweep.json.

Tasks are missions. Each worker process builds the parametric model of a configuration once and
keeps it (:mod:`.worker`); a mission is flown in the worker's own scratch folder and its finished
log comes back to the driver, which writes it into the campaign folder. So a killed worker loses
nothing (Dask runs its missions again elsewhere), re-running with the same folder flies only the
missions whose log is missing or unfinished, and every log -- hence campaign.json -- is the one a
sequential run (:func:`twinguard.verifier.monitor.series`) writes, apart from wall-clock fields.

Imports :mod:`twinguard.verifier.core`, :mod:`twinguard.verifier.monitor`, :mod:`generator` (and distributed).
"""

from .cluster import Cluster, Progress
from .runner import CampaignResult, run_campaign
from .sweep import parse_sets, run_sweep

__all__ = ["Cluster", "Progress", "CampaignResult", "run_campaign", "run_sweep", "parse_sets"]
