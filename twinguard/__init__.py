"""twinguard: risk-aware, formally verified mission planning for predictive digital twins.

The repository's folders are installed as the packages of this one namespace:
:mod:`twinguard.generator` (scenarios, PRISM templates), :mod:`twinguard.verifier` (Storm, planning,
the monitor, the twin, campaigns, the command line), :mod:`twinguard.reports` (figures and pages of
stored runs) and :mod:`twinguard.models` (the bundled templates and scenarios, data only).

The public API (implemented in :mod:`twinguard.verifier.api`, loaded on first use, so that ``import
twinguard`` is quick and needs no Storm):

* :func:`load_scenario` -- a bundled scenario by name, or a scenario file, validated;
* :func:`verify` -- one verification: a frozen :class:`VerifyResult` (verdicts, sound bounds,
  schedulers as data, the model's size, estimates, certificate, timings) that writes ``twinguard
  verify``'s files on request (:meth:`VerifyResult.write`);
* :func:`fly` and :class:`Mission` -- missions flown one manoeuvre at a time with typed
  :class:`MissionSettings`, each a :class:`MissionResult`;
* :func:`evaluate` -- a stored scheduler at a point or over a box of parameters, an :class:`Evaluation`.

Errors a user can cause are :class:`TwinguardError` (its ``exit_code`` is the command's).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from twinguard.verifier.core.runs import version as _version

if TYPE_CHECKING:
    from twinguard.generator import Scenario, load_scenario
    from twinguard.verifier.api.evaluate import Evaluation, evaluate
    from twinguard.verifier.api.mission import Mission, MissionResult, Posterior, fly
    from twinguard.verifier.api.results import Estimate, ModelSize, PropertyResult, SchedulerFile, VerifyResult
    from twinguard.verifier.api.verify import verify
    from twinguard.verifier.core.bounds import Bounds
    from twinguard.verifier.core.errors import TwinguardError
    from twinguard.verifier.monitor.settings import MissionSettings

# public name -> the module that defines it (imported when the name is first used)
_API = {
    "load_scenario": "twinguard.generator",
    "Scenario": "twinguard.generator",
    "verify": "twinguard.verifier.api.verify",
    "VerifyResult": "twinguard.verifier.api.results",
    "ModelSize": "twinguard.verifier.api.results",
    "Estimate": "twinguard.verifier.api.results",
    "PropertyResult": "twinguard.verifier.api.results",
    "SchedulerFile": "twinguard.verifier.api.results",
    "fly": "twinguard.verifier.api.mission",
    "Mission": "twinguard.verifier.api.mission",
    "MissionResult": "twinguard.verifier.api.mission",
    "Posterior": "twinguard.verifier.api.mission",
    "MissionSettings": "twinguard.verifier.monitor.settings",
    "evaluate": "twinguard.verifier.api.evaluate",
    "Evaluation": "twinguard.verifier.api.evaluate",
    "Bounds": "twinguard.verifier.core.bounds",
    "TwinguardError": "twinguard.verifier.core.errors",
}

__version__ = _version()
__all__ = [
    "__version__",
    "load_scenario",
    "Scenario",
    "verify",
    "VerifyResult",
    "ModelSize",
    "Estimate",
    "PropertyResult",
    "SchedulerFile",
    "fly",
    "Mission",
    "MissionResult",
    "Posterior",
    "MissionSettings",
    "evaluate",
    "Evaluation",
    "Bounds",
    "TwinguardError",
]  # __version__ and the names of _API (tests/api/test_import.py checks they agree)


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'twinguard' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # once loaded, an ordinary attribute
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
