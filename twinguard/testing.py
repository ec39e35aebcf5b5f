"""twinguard.testing: property-based tests of scheduler guarantees for your own models and
schedulers (README: "Testing your own schedulers").

* Hypothesis strategies (need ``pip install 'twinguard[testing]'``): :func:`scenario_texts`,
  :func:`scenarios`, :func:`parametric_mdps`, :func:`product_mdps`, :func:`points`, :func:`boxes`,
  :func:`regions`, :func:`posteriors`, :func:`schedulers`;
* the independent reference: :func:`reference_model` (build a model once),
  :func:`reference_evaluation` (a scheduler's safety and expected cost, solved without Storm);
* assertions: :func:`assert_safety_at_least`, :func:`assert_cost_at_most`,
  :func:`assert_safety_over_box`, :func:`assert_storm_agrees`, :func:`assert_bounds_contain`,
  :func:`assert_verified`.

The implementation lives in :mod:`twinguard.verifier.testing`.
"""

from typing import Any

from twinguard.verifier import testing as _impl
from twinguard.verifier.testing import (
    Agreement,
    BoxCheck,
    GeneratedMDP,
    Policy,
    ProductMDP,
    Reference,
    ReferenceModel,
    assert_bounds_contain,
    assert_cost_at_most,
    assert_safety_at_least,
    assert_safety_over_box,
    assert_storm_agrees,
    assert_verified,
    reference_evaluation,
    reference_model,
)


def __getattr__(name: str) -> Any:
    """The strategies, imported on first use (only they need Hypothesis)."""
    if name in _impl.STRATEGIES:
        return getattr(_impl, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "reference_model",
    "ReferenceModel",
    "reference_evaluation",
    "Reference",
    "Policy",
    "GeneratedMDP",
    "ProductMDP",
    "assert_safety_at_least",
    "assert_cost_at_most",
    "assert_safety_over_box",
    "assert_storm_agrees",
    "assert_bounds_contain",
    "assert_verified",
    "Agreement",
    "BoxCheck",
    *_impl.STRATEGIES,
]
