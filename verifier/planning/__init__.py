"""twinguard.verifier.planning: what a plan is and how it is certified.

* :class:`Box` -- a box of parameter values (:func:`credible_box` of posteriors, :func:`parse_box`
  of ``--region`` text);
* :class:`Spec` -- the labels and reward that define safety and cost;
* :class:`Checker` / :class:`Analysis` -- Pmax, the minimum cost, the min-cost and max-safety
  schedulers, their induced chains and the :class:`Certificate` (Storm again, and the independent
  scipy solver of :mod:`.solve`);
* :class:`Solver` -- the cheapest scheduler with P[!crash U goal] >= p (constrained mode);
* :func:`estimates_for` -- the values a model is instantiated with;
* :func:`verify_scenario` / :func:`verify_prism` / :func:`verify_built` with :class:`VerifyOptions`
  (:mod:`.verify_options`) -- the whole ``twinguard verify`` as data, a :class:`Verification` (the
  report, the scheduler documents, the rendered model) that writes its files on request;
  :mod:`.schedulers` makes the scheduler documents.

Talks to Storm only through :mod:`twinguard.verifier.storm`; never imports the reports.
"""

from ._robust_box import Box, credible_box, parse_box
from .certificate import Certificate, agree
from .checker import Analysis, Checker
from .constrained import ConstrainedResult, Solver
from .estimates import estimates_for
from .explain_runs import EXPLANATION
from .spec import Spec
from .verification import Verification
from .verify import EXIT_CODES, verify_built, verify_prism, verify_scenario
from .verify_options import VerifyOptions, check_scenario_options

__all__ = [
    "Box",
    "credible_box",
    "parse_box",
    "Spec",
    "Checker",
    "Analysis",
    "Certificate",
    "agree",
    "Solver",
    "ConstrainedResult",
    "estimates_for",
    "VerifyOptions",
    "Verification",
    "check_scenario_options",
    "verify_built",
    "verify_scenario",
    "verify_prism",
    "EXIT_CODES",
    "EXPLANATION",
]
