"""Hypothesis strategies for tests of schedulers and models: small UAV-delivery scenarios, small
parametric MDPs, parameter points, boxes, posteriors and schedulers of a model. Each draws only
valid input, by construction (no filtering): every scenario validates, every MDP builds and is a
distribution at every admissible parameter value, every box lies strictly inside (0, 1).

Needs Hypothesis (``pip install 'twinguard[testing]'``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from fractions import Fraction

from twinguard.generator import Scenario, parse_scenario
from twinguard.generator.uav import shortest_path_length
from twinguard.verifier.core import risk
from twinguard.verifier.planning import Box

from .generated import Choice, Distribution, GeneratedMDP
from .models import ReferenceModel
from .products import Branch, ProductAction, ProductMDP

try:
    from hypothesis import strategies as st
except ImportError as e:  # pragma: no cover - exercised in a process without hypothesis
    raise ImportError(
        "twinguard.testing's strategies need Hypothesis, which is not installed: pip install 'twinguard[testing]'"
    ) from e

EDGE = 1e-3  # default: parameter values and boxes keep this far from 0 and 1
Cell = tuple[int, int]


def _toml_cells(cells: Sequence[Cell]) -> str:
    return "[" + ", ".join(f"[{x}, {y}]" for x, y in cells) + "]"


@st.composite
def scenario_texts(
    draw: st.DrawFn,
    *,
    max_width: int = 4,
    max_height: int = 3,
    max_targets: int = 2,
    max_no_fly: int = 2,
    failure_levels: tuple[int, int] = (2, 3),
) -> str:
    """The TOML text of a valid small UAV-delivery scenario: a grid of at most ``max_width`` x
    ``max_height`` cells, 1..``max_targets`` targets (each reachable from the one before without
    entering a no-fly cell), up to ``max_no_fly`` no-fly cells, a failure level in
    ``failure_levels``, random costs and priors."""
    w = draw(st.integers(2, max(2, max_width)))
    h = draw(st.integers(1, max(1, max_height)))
    cells = [(x, y) for x in range(w) for y in range(h)]
    start = draw(st.sampled_from(cells))
    targets: list[Cell] = []
    for _ in range(draw(st.integers(1, max(1, max_targets)))):
        prev = targets[-1] if targets else start
        targets.append(draw(st.sampled_from([c for c in cells if c != prev])))
    free = [c for c in cells if c != start and c not in targets]
    no_fly: list[Cell] = draw(st.lists(st.sampled_from(free), max_size=max_no_fly, unique=True)) if free else []
    legs = zip([start] + targets[:-1], targets)
    if any(shortest_path_length(w, h, a, b, set(no_fly)) is None for a, b in legs):
        no_fly = []  # a no-fly cell that cuts a target off: the open grid instead (no filtering)
    level = draw(st.integers(*failure_levels))
    initial = (draw(st.integers(0, level - 1)), draw(st.integers(0, level - 1)))
    gentle, aggressive = draw(st.integers(1, 30)), draw(st.integers(1, 30))
    failure = draw(st.sampled_from([0, 50, 1000]))
    priors = [(draw(st.integers(1, 5)), draw(st.integers(5, 80))) for _ in range(2)]
    threshold = draw(st.sampled_from([0.5, 0.8, 0.9, 0.95]))
    return f"""[scenario]
name = "drawn"
model = "uav_delivery"

[grid]
width = {w}
height = {h}
start = [{start[0]}, {start[1]}]
targets = {_toml_cells(targets)}
no_fly = {_toml_cells(no_fly)}

[damage]
initial = [{initial[0]}, {initial[1]}]
failure_level = {level}

[manoeuvres.gentle]
parameter = "q_gen"
cost = {gentle}

[manoeuvres.aggressive]
parameter = "q_agg"
cost = {aggressive}

[failure]
cost = {failure}

[parameters.q_gen]
prior = {{ alpha = {priors[0][0]}, beta = {priors[0][1]} }}

[parameters.q_agg]
prior = {{ alpha = {priors[1][0]}, beta = {priors[1][1]} }}

[verify]
threshold = {threshold}
"""


def scenarios(**kw: int | tuple[int, int]) -> st.SearchStrategy[Scenario]:
    """Valid small UAV-delivery scenarios, as :class:`~twinguard.generator.Scenario` objects
    (:func:`scenario_texts`, parsed; takes the same keywords)."""
    return scenario_texts(**kw).map(lambda text: parse_scenario(text, "drawn.toml"))  # type: ignore[arg-type]


def _distribution(draw: st.DrawFn, targets: list[int], forward: list[int], must: tuple[int, ...] = ()) -> Distribution:
    """Positive integer weights, normalised, on some of ``targets``: at least one of ``forward``,
    and every state of ``must``."""
    first = draw(st.sampled_from(forward))
    others = draw(st.lists(st.sampled_from(targets), max_size=2, unique=True))
    chosen = sorted({first, *others, *must})
    weights = [draw(st.integers(1, 4)) for _ in chosen]
    total = sum(weights)
    return tuple((t, Fraction(w, total)) for t, w in zip(chosen, weights))


@st.composite
def parametric_mdps(
    draw: st.DrawFn,
    *,
    max_states: int = 5,
    max_actions: int = 3,
    parameters: Sequence[str] = ("p", "q"),
    stopping: bool = True,
    max_cost: int = 20,
) -> GeneratedMDP:
    """A small parametric MDP (:class:`~twinguard.verifier.testing.generated.GeneratedMDP`): up to
    ``max_states`` deciding states with 1..``max_actions`` actions each, every probability affine
    in one of ``parameters`` (or constant), a distribution for every parameter value in [0, 1];
    labels goal, crash and done, the reward cost. ``stopping``: every action moves up the state
    order with positive probability, so every scheduler ends in goal or crash almost surely
    (otherwise an action may loop for ever, and a cost be infinite). Every state is reachable at
    every parameter value (the first action of each moves on to the next, the last one's to goal
    and to crash), and at least one probability depends on a parameter."""
    n = draw(st.integers(1, max(1, max_states)))
    goal, crash = n, n + 1
    params = list(parameters)
    rows = []
    for s in range(n):
        targets = list(range(n + 2))
        forward = list(range(s + 1, n + 2)) if stopping else targets
        choices = []
        for k in range(draw(st.integers(1, max(1, max_actions)))):
            parameter = draw(st.sampled_from([None, *params])) if params else None
            must = ((s + 1,) if s + 1 < n else (goal, crash)) if k == 0 else ()
            low = _distribution(draw, targets, forward, must)
            high = _distribution(draw, targets, forward, must) if parameter else low
            choices.append(Choice(f"a{k}", draw(st.integers(0, max_cost)), low, high, parameter))
        rows.append(tuple(choices))
    mdp = GeneratedMDP(tuple(rows), stopping)
    if params and not mdp.parameters:  # make the first choice depend on the first parameter
        c = rows[0][0]
        # the same successors with the first one's weight doubled (a single successor: the crash added)
        w = [p * (2 if i == 0 else 1) for i, (_, p) in enumerate(c.low)]
        if len(w) == 1:
            other = tuple(sorted({*(t for t, _ in c.low), crash}))
            w = [Fraction(1)] * len(other)
        else:
            other = tuple(t for t, _ in c.low)
        total = sum(w, Fraction(0))
        shifted: Distribution = tuple((t, x / total) for t, x in zip(other, w))
        rows[0] = (Choice(c.action, c.cost, c.low, shifted, params[0]), *rows[0][1:])
        mdp = GeneratedMDP(tuple(rows), stopping)
    return mdp


def _ranges(within: Box | Mapping[str, tuple[float, float]] | Sequence[str], edge: float) -> dict:
    if isinstance(within, Box):
        return dict(within.parameters)
    if isinstance(within, Mapping):
        return {n: (float(lo), float(hi)) for n, (lo, hi) in within.items()}
    return {n: (edge, 1.0 - edge) for n in within}


def points(
    within: Box | Mapping[str, tuple[float, float]] | Sequence[str], *, edge: float = EDGE
) -> st.SearchStrategy[dict[str, float]]:
    """Parameter points ``{name: value}``: inside a box or ``{name: (lo, hi)}``, or, for a list of
    names, each value in [edge, 1 - edge] (strictly inside (0, 1): the model keeps its structure)."""
    ranges = _ranges(within, edge)
    return st.fixed_dictionaries({n: st.floats(lo, hi, allow_nan=False) for n, (lo, hi) in ranges.items()})


@st.composite
def boxes(draw: st.DrawFn, parameters: Sequence[str], *, edge: float = EDGE, max_width: float = 0.2) -> Box:
    """A box of parameter values (:class:`~twinguard.verifier.planning.Box`), every interval
    inside [edge, 1 - edge] and at most ``max_width`` wide (possibly a single point)."""
    out = {}
    for name in parameters:
        lo = draw(st.floats(edge, 1.0 - edge, allow_nan=False))
        width = draw(st.floats(0.0, max_width, allow_nan=False))
        out[name] = (lo, min(lo + width, 1.0 - edge))
    return Box(parameters=out)


def regions(parameters: Sequence[str], **kw: float) -> st.SearchStrategy[str]:
    """Boxes (:func:`boxes`) as the ``--region`` text: ``"0.01<=q_gen<=0.05,0.05<=q_agg<=0.2"``."""
    return boxes(parameters, **kw).map(lambda b: b.region_text())


@st.composite
def posteriors(draw: st.DrawFn, *, max_trials: int = 200, integral: bool = True) -> risk.Beta:
    """A Beta posterior ``Be(a, b)``: a prior's pseudo-counts plus up to ``max_trials`` trials
    (``integral``: whole counts, as conjugate updates of a whole-count prior give)."""
    if integral:
        trials = draw(st.integers(0, max_trials))
        hits = draw(st.integers(0, trials))
        return risk.Beta(draw(st.integers(1, 5)) + hits, draw(st.integers(1, 50)) + trials - hits)
    return risk.Beta(
        draw(st.floats(0.05, float(max_trials), allow_nan=False)),
        draw(st.floats(0.05, float(max_trials), allow_nan=False)),
    )


@st.composite
def schedulers(
    draw: st.DrawFn, model: ReferenceModel, *, randomised: bool = False
) -> dict[tuple[int, ...], str | dict[str, float]]:
    """A memoryless scheduler of ``model``: for every state with a decision to make (keyed by its
    valuation, in :attr:`~twinguard.verifier.testing.models.ReferenceModel.variables` order) an
    action it offers -- or, ``randomised``, a distribution over two of them."""
    out: dict[tuple[int, ...], str | dict[str, float]] = {}
    for key, names in sorted(model.decisions().items()):
        if randomised and draw(st.booleans()):
            a, b = draw(st.lists(st.sampled_from(names), min_size=2, max_size=2, unique=True))
            w = draw(st.sampled_from([0.25, 0.5, 0.75]))
            out[key] = {a: w, b: 1.0 - w}
        else:
            out[key] = draw(st.sampled_from(names))
    return out


@st.composite
def product_mdps(
    draw: st.DrawFn,
    *,
    max_states: int = 4,
    max_actions: int = 2,
    parameters: Sequence[str] = ("p", "q", "r"),
    max_factors: int = 2,
) -> ProductMDP:
    """A small parametric MDP whose every transition probability is a product of factors ``q`` or
    ``1 - q`` of distinct parameters (:class:`~twinguard.verifier.testing.products.ProductMDP`):
    up to ``max_states`` deciding states with 1..``max_actions`` actions each; an action with k
    parameters (0..``max_factors``) has one branch per outcome vector in {0, 1}^k, each to its own
    successor (any state, the goal or the crash). Every state is reachable (the first branch of
    its first action leads on to the next) and at least one action depends on a parameter."""
    n = draw(st.integers(1, max(1, max_states)))
    targets = list(range(n + 2))
    rows = []
    for s in range(n):
        acts = []
        for k in range(draw(st.integers(1, max(1, max_actions)))):
            most = min(max_factors, len(parameters), (len(targets)).bit_length() - 1)
            ps = tuple(draw(st.lists(st.sampled_from(list(parameters)), max_size=most, unique=True)))
            if s == 0 and k == 0 and not ps:
                ps = (parameters[0],)
            vs = ProductMDP.outcomes(len(ps))
            order = draw(st.permutations(targets))
            if k == 0:  # the first action's first branch moves on: every state is reachable
                order = [s + 1] + [t for t in order if t != s + 1]
            succ = order[: len(vs)]
            branches = tuple(Branch(v, int(t)) for v, t in zip(vs, succ))
            acts.append(ProductAction(f"a{k}", ps, draw(st.integers(0, 9)), branches))
        rows.append(tuple(acts))
    return ProductMDP(n, tuple(rows))
