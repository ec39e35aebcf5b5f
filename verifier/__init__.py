"""twinguard.verifier: everything that talks to Storm -- building parametric MDPs once,
instantiating them with risk estimates, checking safety and cost, extracting and certifying
schedulers, and the ``twinguard`` command line."""

__version__ = "0.1.0"

from .analysis import Analysis, Checker, Spec, verdict_of  # noqa: E402
from .model import BuiltModel, build  # noqa: E402
from .pipeline import VerifyOptions, verify_prism, verify_scenario  # noqa: E402
from .risk import Beta, estimate  # noqa: E402
from .storm import Bounds  # noqa: E402

__all__ = ["__version__", "Analysis", "Checker", "Spec", "verdict_of", "BuiltModel", "build",
           "VerifyOptions", "verify_prism", "verify_scenario", "Beta", "estimate", "Bounds"]
