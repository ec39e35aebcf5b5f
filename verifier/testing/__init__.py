"""twinguard.verifier.testing: what a user needs to write property-based tests of scheduler
guarantees for their own models (the public face is :mod:`twinguard.testing`).

* :mod:`.strategies` -- Hypothesis strategies: scenarios, small parametric MDPs, parameter points,
  boxes, posteriors, schedulers of a model (needs Hypothesis: ``pip install 'twinguard[testing]'``;
  the rest of the package does not);
* :mod:`.reference` -- the independent reference evaluation of a scheduler's induced chain
  (:func:`reference_evaluation`): the structure from the Storm layer's build (:mod:`.models`), the
  solve of its own (:mod:`.chain`: exact rational elimination, or scipy with a rigorous error bound);
* :mod:`.assertions` -- assertions with messages that say what failed and where.

Imports the core, the Storm layer, planning and the generator; nothing of the monitor or the CLI.
"""

from typing import Any

from .assertions import (
    Agreement,
    BoxCheck,
    as_box,
    assert_bounds_contain,
    assert_cost_at_most,
    assert_safety_at_least,
    assert_safety_over_box,
    assert_storm_agrees,
    assert_verified,
)
from .chain import Solution, expected_reward, reach_probability
from .generated import Choice, GeneratedMDP
from .models import ModelSource, ReferenceModel, reference_model
from .policies import Policy, SchedulerLike, as_policy
from .products import ProductMDP
from .reference import Reference, reference_evaluation

STRATEGIES = (
    "scenario_texts",
    "scenarios",
    "parametric_mdps",
    "product_mdps",
    "points",
    "boxes",
    "regions",
    "posteriors",
    "schedulers",
)


def __getattr__(name: str) -> Any:
    """The strategies, imported on first use: only they need Hypothesis."""
    if name in STRATEGIES:
        from . import strategies

        return getattr(strategies, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ReferenceModel",
    "ModelSource",
    "reference_model",
    "Policy",
    "SchedulerLike",
    "as_policy",
    "Reference",
    "reference_evaluation",
    "Solution",
    "reach_probability",
    "expected_reward",
    "GeneratedMDP",
    "ProductMDP",
    "Choice",
    "Agreement",
    "BoxCheck",
    "as_box",
    "assert_bounds_contain",
    "assert_cost_at_most",
    "assert_safety_at_least",
    "assert_safety_over_box",
    "assert_storm_agrees",
    "assert_verified",
    *STRATEGIES,
]
