"""Reward structures that Storm builds empty, or with values that are no numbers.

A PRISM reward structure whose items all have the guard ``false`` (or that has no items at all) is
valid: it gives a reward of 0 everywhere. Storm's parser drops those items, builds a reward model
with no vector at all, and then refuses every R property on it ("Reward model for formula is
empty"). A built model's empty reward models are therefore replaced by the explicit zero reward
they stand for (a state-action reward of 0 on every choice), so every check, scheduler and induced
chain sees the cost PRISM gives the structure.

A reward expression that divides by zero (``1/0``) builds as infinity or NaN in doubles; every
value and certificate computed with it would be meaningless, and Storm's multi-objective engine
dies by SIGFPE on it. Such a model is refused (:func:`check_finite`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import stormpy
from stormpy.developer import storage

from twinguard.verifier.core.errors import ModelError

from ._handles import Model


def _zero(value_type: type) -> Any:
    if value_type is float:
        return 0.0
    if value_type is stormpy.Rational:
        return stormpy.Rational(0)
    return stormpy.RationalFunction(stormpy.Polynomial(stormpy.RationalFunctionCoefficient(0)))


def is_empty(reward_model: Any) -> bool:
    """Does the reward model have no state, state-action or transition rewards at all?"""
    return not (
        reward_model.has_state_rewards or reward_model.has_state_action_rewards or reward_model.has_transition_rewards
    )


def empty_reward_models(model: Model) -> list[str]:
    """The names of the model's reward models that Storm built empty."""
    return sorted(name for name, rm in model.reward_models.items() if is_empty(rm))


def with_zero_rewards(model: Model, value_type: type = float) -> Model:
    """``model`` itself when none of its reward models is empty; otherwise the same MDP (matrix,
    labels, state valuations, choice labels and origins) with each empty reward model replaced by
    an explicit zero state-action reward. ``value_type``: float, stormpy.Rational (an exact build) or
    stormpy.RationalFunction (a parametric build)."""
    empty = empty_reward_models(model)
    if not empty:
        return model
    zero = _zero(value_type)
    rewards = {
        name: (
            storage.SparseRewardModel[value_type](optional_state_action_reward_vector=[zero] * model.nr_choices)
            if name in empty
            else rm
        )
        for name, rm in model.reward_models.items()
    }
    comps = storage.SparseModelComponents[value_type](
        transition_matrix=model.transition_matrix, state_labeling=model.labeling, reward_models=rewards
    )
    if model.has_state_valuations():
        comps.state_valuations = model.state_valuations
    if model.has_choice_labeling():
        comps.choice_labeling = model.choice_labeling
    if model.has_choice_origins():
        comps.choice_origins = model.choice_origins
    chain = model.model_type == stormpy.models.ModelType.DTMC
    return (storage.SparseDtmc if chain else storage.SparseMdp)[value_type](comps)


def check_finite(model: Model, path: str) -> None:
    """Every state and state-action reward of a double model is a finite number, else a ModelError
    naming the reward structure, the state and (for a choice) its action."""
    for name, rm in model.reward_models.items():
        for kind, present, values in (
            ("state", rm.has_state_rewards, lambda rm=rm: rm.state_rewards),
            ("state-action", rm.has_state_action_rewards, lambda rm=rm: rm.state_action_rewards),
        ):
            if not present:
                continue
            v = np.asarray(values(), dtype=np.float64)
            bad = np.flatnonzero(~np.isfinite(v))
            if bad.size == 0:
                continue
            i = int(bad[0])
            state, action = i, ""
            if kind == "state-action":
                m = model.transition_matrix  # the error path only: a loop over the states is fine
                state = next(s for s in range(model.nr_states) if m.get_row_group_start(s + 1) > i)
                if model.has_choice_labeling():
                    labels = sorted(model.choice_labeling.get_labels_of_choice(i))
                    action = f", action {labels[0]}" if labels else ""
            where = (
                model.state_valuations.to_string(state).replace("\t", " ")
                if model.has_state_valuations()
                else f"state {state}"
            )
            value = "NaN" if math.isnan(v[i]) else str(v[i])
            raise ModelError(
                f"reward structure \"{name}\": the {kind} reward at {where}{action} is {value}",
                file=path,
                hint="a division by zero in a reward expression? rewards must be finite",
            )
