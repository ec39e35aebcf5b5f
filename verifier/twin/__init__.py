"""twinguard.verifier.twin: the digital twin of the UAV wing.

* :mod:`.sensors` -- the open strain-sensor model and the regularised inverse problem that
  estimates the damage levels from noisy strains (:class:`SensorModel`);
* :mod:`.confusion` -- the estimator's Monte-Carlo confusion matrix and its on-disk cache
  (:class:`Confusion`, :func:`confusion_matrix`);
* :mod:`.network` -- the dynamic network in numpy: the forward :class:`Filter`, expected
  Bernoulli counts, and (re-exported) the damage dynamics of :mod:`.dynamics` and :func:`predict`
  under a policy of :mod:`.forecast`;
* :mod:`.pgmpy_network` -- the same network unrolled in pgmpy, an exact reference (pgmpy is
  imported on first use);
* :mod:`.assimilation` -- the twin inside the monitor loop (:class:`StrainTwin`);
* :mod:`.prediction` -- the mission's predicted damage distributions under the min-cost policy
  (:func:`predict_mission`), the only part that needs Storm; loaded on first access.

Imports :mod:`twinguard.verifier.core`; the prediction also :mod:`twinguard.verifier.storm`,
:mod:`twinguard.verifier.planning` and the generator. Draws no figures.
"""

from .assimilation import StrainTwin, sensor_model_for
from .confusion import Confusion, cache_path, confusion_matrix
from .network import (
    ExpectedTrials,
    Filter,
    Prediction,
    expected_trials,
    filter_sequence,
    panel_matrix,
    policy_arrays,
    predict,
    simulate_trajectory,
    state_index,
    state_levels,
    transition,
)
from .pgmpy_network import pgmpy_filter, pgmpy_predict, unroll
from .sensors import SensorModel, single_threaded_blas

_PREDICTION = ("parse_belief", "predict_mission", "write_prediction")

__all__ = [
    "SensorModel",
    "single_threaded_blas",
    "Confusion",
    "confusion_matrix",
    "cache_path",
    "state_index",
    "state_levels",
    "panel_matrix",
    "transition",
    "Filter",
    "filter_sequence",
    "ExpectedTrials",
    "expected_trials",
    "simulate_trajectory",
    "Prediction",
    "policy_arrays",
    "predict",
    "unroll",
    "pgmpy_filter",
    "pgmpy_predict",
    "StrainTwin",
    "sensor_model_for",
    *_PREDICTION,
]


def __getattr__(name: str):
    """The prediction's functions, imported (with Storm) only when first asked for."""
    if name in _PREDICTION:
        from . import prediction

        return getattr(prediction, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
