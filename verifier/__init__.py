"""twinguard's verifier: risk-aware, formally verified mission planning for digital twins.

Its packages, and what each may import (nothing here is imported eagerly):

* :mod:`verifier.core`     errors, the template contract, the verdict rule, risk measures, option
  values, schema ids, run folders, the mission-log reader -- imports no other twinguard package;
* :mod:`verifier.storm`    the only code that imports stormpy: parse, build once, instantiate, check
  with sound bounds, schedulers, induced chains, arrays, multi-objective queries;
* :mod:`verifier.planning` what a plan is and how it is certified: spec, checker and certificate,
  constrained plans, the independent solver, ``verify`` -- imports core, storm, generator;
* :mod:`verifier.twin`     the digital twin: strain sensors, state estimation, the dynamic network,
  prediction -- imports core (prediction also planning and storm);
* :mod:`verifier.monitor`  the online loop: mission model, plan, log, observation stream, loop,
  summary, campaigns -- imports core, storm, planning, twin, generator;
* :mod:`verifier.cli`      the ``twinguard`` command: parses options, calls one library function,
  formats its result; the only package that imports :mod:`reports`.

Reporting (the top-level :mod:`reports` package beside its templates) reads stored JSON and imports
only :mod:`verifier.core`.
"""

from .core.runs import version as _version

__version__ = _version()
__all__ = ["__version__"]
