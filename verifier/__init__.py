"""twinguard's verifier: risk-aware, formally verified mission planning for digital twins.

Its packages, and what each may import (nothing here is imported eagerly):

* :mod:`.core`     errors, the template contract, the verdict rule, tolerances, risk measures, option
  values, schema ids, run folders, processes, the mission-log reader -- no other twinguard package;
* :mod:`.storm`    the only code that imports stormpy: parse, build once, instantiate, check with
  sound bounds, schedulers, induced chains, arrays, multi-objective queries -- core;
* :mod:`.planning` what a plan is and how it is certified: spec, checker and certificate,
  constrained plans, the independent solver, ``verify`` -- core, storm, generator;
* :mod:`.twin`     the digital twin: strain sensors, state estimation, the dynamic network,
  prediction -- core (prediction also planning, storm and the generator);
* :mod:`.monitor`  the online loop: mission model, plan, log, observation stream, loop, summary,
  sequential campaigns -- core, storm, planning, twin, generator;
* :mod:`.campaign` campaigns and sweeps on a Dask cluster -- core, monitor, generator;
* :mod:`.testing`  what users need to test their own schedulers (the public face is
  :mod:`twinguard.testing`): Hypothesis strategies, the independent reference evaluation of an
  induced chain, assertions -- core, storm, planning, generator;
* :mod:`.cli`      the ``twinguard`` command: parses options, calls one library function, formats its
  result -- everything (the only package that imports :mod:`twinguard.reports`).

Reporting (:mod:`twinguard.reports`, beside its templates) reads stored JSON and imports only
:mod:`.core`. ``tests/test_layering.py`` holds these rules as a table and enforces them on every
import of the source.
"""

from .core.runs import version as _version

__version__ = _version()
__all__ = ["__version__"]
