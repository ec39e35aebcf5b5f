"""A robust step's plan evaluated on its own chain and certified inductively over the box
(twinguard.verifier.planning._robust_chain, _robust_step): on random small parametric MDPs and random
sequences of boxes, the certified worst-case bounds hold against Storm's sound values of the plan's
induced chain at every corner of the box and at random points inside it, agree with the robust
value iteration over the whole model within their widths, are the same with nature's corners
warm-started from the box before, and the step's certificate needs no Storm; an ill-conditioned
box (nature keeps the chain going for ~1e12 steps) falls back to parameter lifting."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twinguard.verifier import storm
from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.planning import Checker
from twinguard.verifier.planning._robust_box import Box
from twinguard.verifier.planning._robust_chain import RobustChain, check, terms_of
from twinguard.verifier.planning.policy_values import Policy
from twinguard.verifier.planning.robust import RobustPlan, RobustPlanner

PARAMS = ("qa", "qb")


def pmdp_prism(n: int, actions: list[list[tuple[int | None, dict[int, int], int]]]) -> str:
    """A parametric PRISM MDP: states 0..n-1, goal n, crash n+1. An action (param, weights, cost)
    crashes with probability ``param`` (None: 1/10) and otherwise moves by the weights (exact
    fractions), every weight list holding goal or crash: every policy stops for every q in (0, 1)."""
    lines = ["mdp", *(f"const double {p};" for p in PARAMS), "module m", f"  s : [0..{n + 1}] init 0;"]
    for s, acts in enumerate(actions):
        for a, (param, weights, _) in enumerate(acts):
            total = sum(weights.values())
            q = PARAMS[param] if param is not None else "1/10"
            rhs = " + ".join(f"(1-{q})*{w}/{total}:(s'={t})" for t, w in sorted(weights.items()))
            lines.append(f"  [a{s}_{a}] s={s} -> {q}:(s'={n + 1}) + {rhs};")
    lines += [f"  [stop] s>={n} -> true;", "endmodule", 'rewards "cost"']
    for s, acts in enumerate(actions):
        for a, (_, _, cost) in enumerate(acts):
            lines.append(f"  [a{s}_{a}] true : {cost};")
    lines += ["endrewards", f'label "goal" = s={n};', f'label "crash" = s={n + 1};', f'label "done" = s>={n};']
    return "\n".join(lines) + "\n"


@st.composite
def models(draw):
    n = draw(st.integers(2, 6))
    actions = []
    for s in range(n):
        acts = []
        for a in range(draw(st.integers(1, 3))):
            targets = draw(st.lists(st.integers(0, n), min_size=1, max_size=3, unique=True))
            weights = {t: draw(st.integers(1, 9)) for t in targets}
            if s == 0 and a == 0:
                weights.setdefault(1, 1)  # state 1 is reached (and with it both parameters)
            param = s if s < 2 and a == 0 else draw(st.sampled_from([0, 1, None]))  # both parameters used
            acts.append((param, weights, draw(st.integers(1, 9))))
        actions.append(acts)
    return n, actions


@st.composite
def box_sequences(draw):
    """Two to four boxes, each moved a little from the one before (as a posterior's box moves)."""
    lo = {p: draw(st.floats(0.02, 0.6)) for p in PARAMS}
    width = {p: draw(st.floats(0.0, 0.3)) for p in PARAMS}
    boxes = []
    for _ in range(draw(st.integers(2, 4))):
        boxes.append(Box({p: (lo[p], min(0.95, lo[p] + width[p])) for p in PARAMS}))
        for p in PARAMS:
            lo[p] = min(0.9, max(0.01, lo[p] + draw(st.floats(-0.05, 0.05))))
            width[p] = max(0.0, width[p] * draw(st.floats(0.5, 1.1)))
    return boxes


def _planner(tmp_path, n, actions) -> RobustPlanner:
    path = tmp_path / "p.prism"
    path.write_text(pmdp_prism(n, actions))
    built = storm.build(path, stochastic_by_construction=True)
    return RobustPlanner(built, Checker(built.program), stopping=True)


def _storm(planner: RobustPlanner, rows: np.ndarray, q: dict, s: int) -> tuple[Bounds, Bounds]:
    """Storm's sound safety and cost of the plan's induced chain of the MDP instantiated at q."""
    mdp = storm.with_initial_state(planner.built.instantiate(q), s)
    sched = storm.set_choices(planner.checker.scheduler(mdp, "min_cost"), rows - planner.groups[:-1])
    dtmc = storm.induced(mdp, sched, what="applying the robust plan")
    return planner.checker.safety(dtmc, dtmc=True, stopping=True), planner.checker.value(dtmc, "dtmc_cost")


@settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck))
@given(model=models(), boxes=box_sequences(), seed=st.integers(0, 2**16), mode=st.sampled_from(["penalty", "safety"]))
def test_certified_chain_bounds_hold_at_the_corners_and_inside_and_match_the_value_iteration(
    tmp_path_factory, model, boxes, seed, mode
):
    n, actions = model
    planner = _planner(tmp_path_factory.mktemp("rc"), n, actions)
    warm = RobustPlanner(planner.built, planner.checker, stopping=True)
    warm.warm.enabled = True
    rng = np.random.default_rng(seed)
    s = 0
    for box in boxes:
        plan = planner.plan(box, mode=mode, state=s, on_chain=True)
        assert plan.proof is not None and plan.proof.proven  # well-conditioned: no fallback
        cert = planner.certify_step(plan)
        assert cert["certificate"] == "inductive" and cert["proven"]
        # the value iteration over the whole model (the route before): the same worst case
        vi = planner.plan(box, mode=mode, state=s)
        assert np.array_equal(vi.rows, plan.rows)
        for mine, theirs in ((plan.safety, vi.safety), (plan.cost, vi.cost)):
            assert mine.lower <= mine.value <= mine.upper
            assert mine.lower <= theirs.upper + 1e-12 and theirs.lower <= mine.upper + 1e-9 * max(1.0, theirs.upper)
        # nature's corners warm-started from the box before: the same bounds
        again = warm.plan(box, mode=mode, state=s, on_chain=True)
        assert again.proof is not None and again.proof.proven
        assert np.array_equal(again.rows, plan.rows)
        for a, b in ((again.safety, plan.safety), (again.cost, plan.cost)):
            assert a.lower <= b.upper and b.lower <= a.upper
        ws, wc = Bounds.of_dict(cert["worst_case_safety"]), Bounds.of_dict(cert["worst_case_cost"])
        points = box.corners() + [{p: float(rng.uniform(box.lo(p), box.hi(p))) for p in PARAMS} for _ in range(3)]
        for q in points:
            safety, cost = _storm(planner, plan.rows, q, s)
            # proven for every q of the box: the worst-case safety's lower bound and cost's upper bound
            assert ws.lower <= safety.upper and plan.safety.lower <= safety.upper
            assert wc.upper >= cost.lower and plan.cost.upper >= cost.lower
        for k in cert["corners"]:  # the engine's corner values against Storm's
            safety, cost = _storm(planner, plan.rows, k["q"], s)
            assert k["safety"]["lower"] <= safety.upper and safety.lower <= k["safety"]["upper"]
            assert k["cost"]["lower"] <= cost.upper and cost.lower <= k["cost"]["upper"]


def test_the_check_refuses_a_vector_that_is_not_a_sub_or_super_solution(tmp_path):
    planner = _planner(tmp_path, 2, [[(0, {1: 1, 2: 1}, 3)], [(1, {0: 2, 2: 1}, 4)]])
    box = Box({"qa": (0.1, 0.2), "qb": (0.3, 0.4)})
    plan = planner.plan(box, state=0, on_chain=True)
    assert plan.proof is not None
    rc = RobustChain(planner.am, terms_of(planner.am), Policy(planner.am, plan.rows).chain(0), box)
    x, _, _ = rc.solve("safety")
    live = rc.live
    assert check(rc, np.where(live, x * 0.999, x), "safety", upper=False)
    assert not check(rc, np.where(live, x * 1.001, x), "safety", upper=False)  # above the fixed point
    assert check(rc, np.where(live, np.minimum(1.0, x * 1.001), x), "safety", upper=True)
    assert not check(rc, np.where(live, x * 0.999, x), "safety", upper=True)
    bad = x.copy()
    bad[~live] = 0.5  # a done state's value is fixed
    assert not check(rc, bad, "safety", upper=False)


LOOP = """mdp
const double qa;
module m
  s : [0..2] init 0;
  [go] s=0 -> qa/2:(s'=1) + qa/2:(s'=2) + (1-qa):(s'=0);
  [stop] s>=1 -> true;
endmodule
rewards "cost"
  [go] true : 3;
endrewards
label "goal" = s=1;
label "crash" = s=2;
label "done" = s>=1;
"""


def test_an_ill_conditioned_box_falls_back_to_parameter_lifting(tmp_path):
    """With qa ~ 1e-9 the plan's chain loops ~1e9 steps before it stops (cost 3/qa): the inductive
    bounds are far wider than the precision, so the step proves its bounds by parameter lifting
    instead (the plan's own bounds here the trivial ones: the value iteration needs ~1e9 sweeps on
    such a box); at qa ~ 0.1 the inductive certificate stands."""
    path = tmp_path / "loop.prism"
    path.write_text(LOOP)
    built = storm.build(path, stochastic_by_construction=True)
    planner = RobustPlanner(built, Checker(built.program), stopping=True)
    rows = planner.groups[:-1].copy()  # the only plan
    box = Box({"qa": (1e-9, 2e-9)})
    proof = planner.evaluate_on_chain(box, rows, 0)
    assert proof.cost is None and not proof.proven
    plan = RobustPlan(
        box=box,
        state=0,
        rows=rows,
        objective="min_worst_case_cost",
        safety=Bounds(0.0, 0.0, 1.0),
        cost=Bounds(0.0, 0.0, float("inf")),
        max_safety=Bounds(1.0, 0.0, 1.0),
        proof=proof,
    )
    cert = planner.certify_step(plan)
    assert cert["certificate"] == "lifting" and "parameter lifting" in cert["engine"]
    assert cert["corners"] and cert["worst_case_cost"]["lower"] >= 1e9  # Storm's corners: 3 / qa
    well = planner.plan(Box({"qa": (0.1, 0.2)}), state=0, on_chain=True)
    cert = planner.certify_step(well)
    assert cert["certificate"] == "inductive"
    assert cert["worst_case_cost"]["lower"] <= 30.0 <= cert["worst_case_cost"]["upper"]  # 3 / 0.1
    assert well.cost.upper >= 30.0 - 1e-9  # the proven worst case covers q = 0.1


@pytest.mark.parametrize("objective", ["safety", "cost"])
def test_nature_policy_iteration_ends_at_the_same_values_from_any_start(tmp_path, objective):
    planner = _planner(tmp_path, 3, [[(0, {1: 2, 3: 1}, 3), (1, {2: 1}, 1)], [(1, {0: 1, 3: 1}, 2)], [(0, {1: 1}, 5)]])
    box = Box({"qa": (0.05, 0.3), "qb": (0.2, 0.5)})
    plan = planner.plan(box, state=0, on_chain=True)
    rc = RobustChain(planner.am, terms_of(planner.am), Policy(planner.am, plan.rows).chain(0), box)
    x0, c0, _ = rc.solve(objective)
    for start in range(len(rc.corners)):
        x, c, _ = rc.solve(objective, np.full(rc.n, start))
        assert np.allclose(x, x0, rtol=1e-12, atol=1e-12)  # corners may differ where they tie


def test_multilinear_entries_the_rover_certified_on_its_chain_within_storms_corners(tmp_path):
    """The bundled rover (entries such as q_slip*(1-q_wear)): nature's reply is the best of the box's
    corners; the chain's certified bounds overlap the value iteration's and hold against Storm's
    values of the plan at every corner."""
    from twinguard.generator.scenario import models_dir
    from twinguard.generator.twin import load_twin
    from twinguard.verifier.monitor import MissionModel

    twin = load_twin(models_dir() / "rover.toml").with_options(constants={"N": "5"})
    mm = MissionModel(twin, tmp_path)
    planner = RobustPlanner(mm.built, mm.checker, stopping=mm.stopping)
    assert planner.am.multilinear and planner.structure.split().products
    s = storm.initial_state(mm.built.model, what="the rover's start")
    box = Box({"q_slip": (0.15, 0.25), "q_wear": (0.05, 0.1), "q_heat": (0.1, 0.2)})
    for mode in ("penalty", "safety"):
        plan = planner.plan(box, mode=mode, state=s, on_chain=True)
        cert = planner.certify_step(plan)
        assert cert["certificate"] == "inductive"
        vi = planner.plan(box, mode=mode, state=s)
        for mine, theirs in ((plan.safety, vi.safety), (plan.cost, vi.cost)):  # both enclose the value
            assert mine.lower <= theirs.upper and theirs.lower <= mine.upper
        for q in box.corners():
            safety, cost = _storm(planner, plan.rows, q, s)
            assert plan.safety.lower <= safety.upper and plan.cost.upper >= cost.lower
