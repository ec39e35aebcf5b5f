"""twinguard's numerical tolerances, written once: every comparison of floating-point numbers that
is not exact reads its slack from here.

Sound bounds need no slack but floating-point rounding, so each tolerance below is a rounding
allowance, never a modelling approximation; the verdict rule itself (:mod:`.bounds`) uses none.
"""

from __future__ import annotations

# Two sound computations of the same quantity (Storm and the scipy re-check, Storm's optimum and
# an evaluated policy, two robust iterations) may differ by rounding: relatively and absolutely this
# much. A scheduler extracted by value iteration is optimal only up to the solver's precision, which
# the certificate allows for separately.
ROUNDING = 1e-9
# absolute slack of the certificate's interval overlap (values near 0)
AGREE_ABS = 1e-12
# a choice within this (absolute) of a state's robust safety optimum counts as one of the safest
TIE = 1e-9
# policy iteration (twinguard.verifier.planning.policy_iteration): a state keeps its row unless another is
# better by more than this, relative to the state's best value (then it takes the first row within this of
# the best): a thousand times the rounding of the policy's values (about 1e-15 relative, so that equally good
# rows are seen as tied and the iteration cannot cycle among them), and small enough that the row kept costs
# the certified lower bound little (the paper's model has rows better by 1e-10 relative, and they matter)
POLICY_TIE = 1e-9
# the refined solve behind a certified tie (Engine.tied): its policy iteration keeps a row only against rows
# better by more than this (relative), so that its certified lower bound of the optimum is tight to about
# this much -- near the values' own rounding, far below POLICY_TIE, which the tie itself is judged by
POLICY_TIE_REFINED = 1e-13
# a constrained plan aims this much above p, so a policy on the bound survives rounding
MARGIN = 1e-9
# a value this close to 1 is tried for "exactly 1" by Storm's qualitative (graph) check
NEAR_ONE = 1e-9
# a distribution's probabilities (a row of a model, a --belief) must sum to 1 within this
STOCHASTIC = 1e-9
# a recorded number recomputed from the records (a log's cumulative cost) must match within this (relative)
RECORDED = 1e-9
# the error bound of a policy's chain solve is inflated by this factor's excess over 1, for the
# rounding of the bound's own arithmetic
BOUND_INFLATION = 1e-9
# the shield's sums counted downwards (twinguard.verifier.planning.shield_values): a row's value
# sum_j P(j) L(j) in floating point is lowered by (terms + parameters + SHIELD_ROUNDINGS) machine
# epsilons of its magnitude, 1 % more -- each term's product and addition, each parameter's
# product with its value, and the two roundings of the budget's own update (a division, a product)
SHIELD_ROUNDINGS = 5


def at_most(a: float, b: float, slack: float = ROUNDING) -> bool:
    """``a <= b`` up to rounding: within ``slack`` relatively and absolutely."""
    return a <= b * (1.0 + slack) + slack if b >= 0 else a <= b * (1.0 - slack) + slack


def at_least(a: float, b: float, slack: float = ROUNDING) -> bool:
    """``a >= b`` up to rounding: within ``slack`` relatively and absolutely."""
    return at_most(b, a, slack)
