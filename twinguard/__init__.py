"""twinguard: risk-aware, formally verified mission planning for predictive digital twins.

The repository's folders are installed as the packages of this one namespace:
:mod:`twinguard.generator` (scenarios, PRISM templates), :mod:`twinguard.verifier` (Storm, planning,
the monitor, the twin, campaigns, the command line), :mod:`twinguard.reports` (figures and pages of
stored runs) and :mod:`twinguard.models` (the bundled templates and scenarios, data only).
"""

from twinguard.verifier.core.runs import version as _version

__version__ = _version()
__all__ = ["__version__"]
