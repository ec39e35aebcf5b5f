"""The values twinguard's options and scenario fields take, written once: the command line, the
scenario validator, the verifier and the monitor all read them from here."""

from __future__ import annotations

import math
import sys

from .errors import UsageError

# risk measures of a Beta posterior (twinguard.verifier.core.risk.estimate)
RISK_MEASURES = ("cvar", "var", "map", "mean", "worst")
# robust: plan against every q of a credible box of the posteriors (twinguard.verifier.planning.robust); the
# point results next to it are at the CVaR estimates
ROBUST = "robust"


def point_estimator(estimator: str) -> str:
    """The risk measure of a run's point estimates: the estimator itself, CVaR for a robust run."""
    return "cvar" if estimator == ROBUST else estimator


# what instantiates a parameter in `verify`: a risk measure, a value given on the command line, or
# the credible box (robust)
ESTIMATORS = RISK_MEASURES + ("fixed", ROBUST)
# penalty: the min expected cost scheduler (failure cost included); constrained: the cheapest
# scheduler with P[!crash U goal] >= p
MODES = ("penalty", "constrained")
DEFAULT_MODE = "penalty"  # the paper's "best estimate" case
# exact: the damage state is observed; strain: estimated from simulated strain sensors
SENSING = ("exact", "strain")
# how an observed step becomes Bernoulli trials of its manoeuvre class: one per panel (each panel's
# advance is its own trial: consistent for two independent panels) or one per step, as the paper
# counts ("X_i = 1 if the state at time i differs from the state at time i-1")
TRIALS = ("per_panel", "per_step")
# how the monitor plans each step: the engine (one Storm call per estimate, decisions certified on
# the flown policy's own chain) or Storm's full re-verification at every step
PLANNERS = ("engine", "storm")
DEFAULT_PLANNER = "engine"
DEFAULT_FAST_PATH = True  # the engine flies a policy certified at the new estimate before Storm's solve
DEFAULT_GAP = 0.01  # the engine's fast path holds while the logged gap stays within 1 %
# the built-in pilots of `monitor --pilot` (twinguard.verifier.monitor.pilots); any other value names
# a file of proposals (- : stdin). A built-in name wins over a file of that name: ./NAME is the file.
PILOTS = ("adversarial", "greedy-cost", "random")
PILOT_FUNCTION = "function"  # the settings' name of a pilot given as a Python function (the API)
# the file names a PRISM model has (any other target of verify or inspect names a scenario)
PRISM_SUFFIXES = (".prism", ".nm", ".pm")
# how `predict` computes the paper's network: numpy, or pgmpy's variable elimination (exact, slow)
ENGINES = ("numpy", "pgmpy")
# what `export` writes: Storm's DRN, Graphviz dot, PRISM's explicit files (.tra, .lab, .sta, rewards)
EXPORT_FORMATS = ("drn", "dot", "prism-explicit")

DEFAULT_ESTIMATOR = "cvar"  # the scenarios' risk measure; also a PRISM file's, where --posterior gives priors
DEFAULT_ALPHA = 0.25  # the paper's upper-tail level of VaR / CVaR
DEFAULT_EPSILON = 0.01  # worst case = the (1 - epsilon) quantile
DEFAULT_THRESHOLD = 0.99  # p of P>=p [!crash U goal] where neither scenario nor option gives one
DEFAULT_PRECISION = 1e-6  # relative precision of Storm's sound value iteration

# verify --method: Storm's sound solution methods (the MDP's min-max solver and the chain's linear
# equation solver alike). "topological" is Storm's default in its sound environment: the strongly
# connected components in topological order, each solved by optimistic value iteration.
METHODS = ("topological", "interval-iteration", "optimistic-value-iteration")
DEFAULT_METHOD = "topological"
# Storm's other methods, refused with the reason (measured with stormpy 2.0 in its sound environment)
UNSOUND_METHODS = {
    "sound-value-iteration": "Storm 2.0's sound value iteration gave a lower bound of a minimal expected "
    "reward above its exact value (5.5102066 > 270/49 = 5.5102041 on a 4-state model with cycles: "
    "tests/planning/test_methods.py), and twinguard's cost is one",
    "value-iteration": "plain value iteration gives no sound bounds (Storm reports only the a-priori "
    "ones, e.g. [v, 1] for a probability)",
    "policy-iteration": "Storm 2.0's policy iteration has no sound mode: with soundness forced it did "
    "not finish on a 312-state model in ten minutes",
    "linear-programming": "Storm's LP solver works in floating point without error bounds (it reports "
    "only the a-priori ones, [0, 1] for a probability)",
    "rational-search": "rational search needs exact arithmetic: in floating point Storm stops with "
    "'Exceeded precision of double'",
}


def check_method(method: str) -> str:
    """``method`` if it is one of :data:`METHODS`; an unsound or unknown one is a UsageError naming why."""
    if method in METHODS:
        return method
    if method in UNSOUND_METHODS:
        raise UsageError(
            f"--method {method} is refused: {UNSOUND_METHODS[method]}",
            hint=f"twinguard decides only on sound bounds: use one of {', '.join(METHODS)}",
        )
    raise UsageError(f"unknown --method {method!r}", hint=f"use one of {', '.join(METHODS)}")


# verify --exact: rational arithmetic end to end, refused above this many states. Measured (2 shared
# cores): the exact part took 0.07 s at 324 states, 0.6 s at 2,250 and 6 s at 8,064 (test scenarios),
# and had not finished after 150 s at the bundled uav_delivery's 35,784; the rationals' digits grow
# with the model (265 digits at 324 states), and every step's cost with them
MAX_EXACT_STATES = 5_000

DEFAULT_CREDIBILITY = 0.95  # posterior mass of the robust estimator's credible box
DEFAULT_SEED = 0  # a simulated mission's seed where neither --seed nor [monitor] seed gives one
DEFAULT_PATHS = 10  # `explain -k`: the most probable crash paths listed
STEP_PATHS = 3  # `monitor --explain-steps`: the crash paths of each planned step's explanation file
CRITICAL_LISTED = 10  # the critical states an explanation lists (the most crash mass first)
CRITICAL_STORED = 5000  # at most this many states' crash masses are stored for the figures

# limits of the work one command may ask for (the README's "Guarantees and limits")
DEFAULT_MAX_STATES = 2_000_000  # --max-states: refused above (scenario estimate, built size, memory)
BYTES_PER_STATE = 2048  # memory a one-shot check may use per allowed state (measured: ~900 B)
DEFAULT_TIME_LIMIT = 3600.0  # --time-limit of a one-shot verify or inspect, in seconds
# the longest line a line reader takes, in bytes (longer: refused naming the line, never read whole)
MAX_OBSERVATION_LINE = 1 << 20  # an observation line (one is about 100 bytes)
MAX_LOG_LINE = 16 << 20  # a mission-log record (the largest, a header, is some kilobytes)


def check_credibility(c: float) -> float:
    """A credible box's posterior mass, checked: strictly between 0 and 1."""
    if not isinstance(c, (int, float)) or isinstance(c, bool) or not math.isfinite(c) or not 0.0 < c < 1.0:
        raise UsageError(
            f"--credibility must lie strictly between 0 and 1, got {c!r}",
            hint="e.g. --credibility 0.95: the box holds 95 % of the posterior",
        )
    return float(c)


# the smallest probability a parameter may take besides 0: the smallest normal double. Storm reads a
# value it substitutes as a constant back through its expression evaluator (ExprTk), which cannot
# parse a subnormal number ("Invalid numeric token"); every command refuses one alike.
SMALLEST_PROBABILITY = sys.float_info.min  # 2.2250738585072014e-308


def probability_problem(value) -> str | None:
    """What is wrong with ``value`` as a parameter's probability (None: nothing): it must be a
    finite number in [0, 1], and 0 or at least SMALLEST_PROBABILITY."""
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or not 0.0 <= value <= 1.0
    ):
        return f"{value!r} is not a probability in [0, 1]"
    if 0.0 < value < SMALLEST_PROBABILITY:
        return (
            f"{value!r} is a subnormal number: a probability must be 0 or at least {SMALLEST_PROBABILITY!r} "
            "(the smallest normal double, the least value Storm reads)"
        )
    return None


def check_probability(value, what: str) -> float:
    """A parameter's probability (a damage probability given on the command line, a true value, an
    estimate the model is built at), checked by :func:`probability_problem`; UsageError naming
    ``what``."""
    problem = probability_problem(value)
    if problem:
        raise UsageError(f"{what} = {problem}", hint=f"give 0, or a value in [{SMALLEST_PROBABILITY!r}, 1]")
    return float(value)
