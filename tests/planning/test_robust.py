"""Robust plans over credible boxes: the box holds its mass, the certificate's lower bound holds at
every q of the box (Storm on the instantiated induced chain and an independent scipy solve), a
grid over the box confirms the worst case, the robust plan is at least as safe over the box as the
CVaR and MAP plans, and Storm's interval MDP agrees with the robust value iteration."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import stats

from tests.support import TINY_GRID, scenario_toml
from twinguard.generator import parse_scenario, write_model
from twinguard.verifier import storm
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.risk import Beta, cvar, map_estimate
from twinguard.verifier.planning import Checker, solve
from twinguard.verifier.planning._robust_box import credible_box, parse_box
from twinguard.verifier.planning._robust_vi import deterministic
from twinguard.verifier.planning.robust import RobustPlanner, certify_rows

PRIORS = {"q_gen": Beta(3, 60), "q_agg": Beta(3, 25)}


@settings(max_examples=40, deadline=None)
@given(
    a=st.floats(0.5, 400),
    b=st.floats(0.5, 4000),
    a2=st.floats(0.5, 400),
    b2=st.floats(0.5, 4000),
    c=st.floats(0.05, 0.999),
)
def test_the_credible_box_holds_its_mass_strictly_inside_the_unit_interval(a, b, a2, b2, c):
    post = {"x": Beta(a, b), "y": Beta(a2, b2)}
    box = credible_box(post, c)
    assert box.level == pytest.approx(c**0.5, rel=1e-12)
    mass = 1.0
    for name, (lo, hi) in box.parameters.items():
        assert 0.0 < lo <= hi < 1.0
        d = post[name]
        m = stats.beta.cdf(hi, d.a, d.b) - stats.beta.cdf(lo, d.a, d.b)
        assert m >= box.level - 1e-9  # moving an endpoint off 0/1 only enlarges the box
        mass *= m
    assert mass >= c - 1e-9 and box.mass == pytest.approx(mass, rel=1e-9)


def test_bad_credibility_and_regions_are_input_errors():
    for c in (0.0, 1.0, -0.1, float("nan"), 2):
        with pytest.raises(UsageError, match="credibility"):
            credible_box(PRIORS, c)
    for text, msg in (
        ("0.1<=q_gen<=0.2", "missing: q_agg"),
        ("0<=q_gen<=0.2,0.1<=q_agg<=0.2", "0 < LO"),
        ("0.3<=q_gen<=0.2,0.1<=q_agg<=0.2", "0 < LO"),
        ("q_gen=0.1", "LO<=NAME<=HI"),
        ("0.1<=q_x<=0.2", "not a parameter"),
        ("0.1<=q_gen<=0.2,0.1<=q_gen<=0.3", "twice"),
    ):
        with pytest.raises(UsageError, match=msg):
            parse_box(text, ["q_gen", "q_agg"])


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("robust")
    s = parse_scenario(
        scenario_toml(
            **TINY_GRID,
        ),
        str(folder / "t.toml"),
    )
    prism, _ = write_model(s, folder)
    built = storm.build(prism, stochastic_by_construction=True)
    checker = Checker(built.program)
    planner = RobustPlanner(built, checker, stopping=checker.stops(built.instantiate({"q_gen": 0.5, "q_agg": 0.5})))
    box = credible_box(PRIORS, 0.95)
    plans = {m: planner.plan(box, mode=m) for m in ("penalty", "safety")}
    certs = {m: planner.certify(p) for m, p in plans.items()}
    return built, checker, planner, box, plans, certs


def _at(planner, rows, q):
    """The deterministic plan's safety and cost at q by an independent scipy solve of its chain."""
    am, s = planner.am, int(planner.built.model.initial_states[0])
    M = am.matrix(q)[rows].tocsr()
    safety = solve.reach_probability(M, am.goal, am.crash)[s]
    cost = solve.expected_reward(M, np.where(am.done, 0.0, am.costs(q)[rows]), am.done)[s]
    return float(safety), float(cost)


def _storm_at(planner, checker, rows, q):
    """Storm's sound safety and cost of the plan on the induced chain of the MDP instantiated at q."""
    mdp = planner.built.instantiate(q)
    sched = storm.set_choices(checker.scheduler(mdp, "min_cost"), rows - planner.groups[:-1])
    dtmc = storm.induced(mdp, sched, what="applying the plan")
    return checker.safety(dtmc, dtmc=True, stopping=True), checker.value(dtmc, "dtmc_cost")


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(u=st.floats(0, 1), v=st.floats(0, 1))
def test_the_certified_lower_bound_holds_at_every_q_of_the_box(tiny, u, v):
    built, checker, planner, box, plans, certs = tiny
    (lg, hg), (la, ha) = box.parameters["q_gen"], box.parameters["q_agg"]
    q = {"q_gen": lg + u * (hg - lg), "q_agg": la + v * (ha - la)}
    for mode, plan in plans.items():
        safe, cost = _at(planner, plan.rows, q)
        storm_safe, storm_cost = _storm_at(planner, checker, plan.rows, q)
        worst_s, worst_c = certs[mode]["worst_case_safety"], certs[mode]["worst_case_cost"]
        assert storm_safe.upper >= worst_s["lower"] and safe >= worst_s["lower"] - 1e-12
        assert storm_cost.lower <= worst_c["upper"] and cost <= worst_c["upper"] * (1 + 1e-12)
        assert safe >= plan.safety.lower - 1e-12 and cost <= plan.cost.upper * (1 + 1e-12)


def test_a_grid_over_the_box_confirms_the_worst_case(tiny):
    built, _, planner, box, plans, certs = tiny
    (lg, hg), (la, ha) = box.parameters["q_gen"], box.parameters["q_agg"]
    for mode, plan in plans.items():
        grid = [
            _at(planner, plan.rows, {"q_gen": g, "q_agg": a})
            for g in np.linspace(lg, hg, 7)
            for a in np.linspace(la, ha, 7)
        ]
        worst_safe, worst_cost = min(s for s, _ in grid), max(c for _, c in grid)
        ws, wc = certs[mode]["worst_case_safety"], certs[mode]["worst_case_cost"]
        assert ws["lower"] <= worst_safe + 1e-12 and wc["upper"] >= worst_cost * (1 - 1e-12)
        # the model is monotone in q: the worst case sits at the upper corner, which is on the grid
        assert worst_safe - ws["lower"] <= 1e-5 and wc["upper"] - worst_cost <= 1e-5 * worst_cost
        corner = _at(planner, plan.rows, {"q_gen": hg, "q_agg": ha})
        assert ws["lower"] <= corner[0] and plan.safety.lower <= corner[0] + 1e-12


def test_the_robust_plan_is_at_least_as_safe_over_the_box_as_the_cvar_and_map_plans(tiny):
    built, checker, planner, box, plans, certs = tiny
    robust = certs["safety"]["worst_case_safety"]
    for estimate in (cvar, lambda d, _a: map_estimate(d)):
        q = {n: estimate(d, 0.25) for n, d in PRIORS.items()}
        mdp = built.instantiate(q)
        rows = planner.groups[:-1] + storm.scheduler_choices(checker.scheduler(mdp, "min_cost"), mdp.nr_states)
        ra = planner.arrays(box)
        probs = deterministic(planner.am, rows)
        s = int(built.model.initial_states[0])
        vs, vc = ra.solve("safety", policy=probs).at(s), ra.solve("cost", policy=probs).at(s)
        other = certify_rows(
            built,
            checker,
            planner.template(),
            rows - planner.groups[:-1],
            box,
            s,
            vs,
            vc,
            stopping=True,
            precision=1e-6,
        )
        assert robust["value"] >= other["worst_case_safety"]["value"] - 1e-6
        assert robust["lower"] >= other["worst_case_safety"]["lower"] - 1e-6


def test_storms_interval_mdp_agrees_with_the_robust_value_iteration(tiny):
    _, _, planner, box, plans, _ = tiny
    check = planner.storm_cross_check(box, plans["safety"])
    assert check["ok"] and check["agree_within_precision"], check


def test_penalty_plan_is_cheaper_in_the_worst_case_and_the_safety_plan_safer(tiny):
    _, _, _, _, plans, certs = tiny
    assert plans["penalty"].cost.lower <= plans["safety"].cost.upper
    assert plans["safety"].safety.upper >= plans["penalty"].safety.lower
    assert certs["penalty"]["proven"] and certs["safety"]["proven"]


def _without_seconds(cert: dict) -> dict:
    return {k: v for k, v in cert.items() if k != "seconds"}


def test_what_a_planner_keeps_between_plans_changes_no_number(tiny):
    """The planner keeps the last box's safety optimum, its lifting template and the choices set in
    it: a planner that has planned and certified other boxes and plans gives, bit for bit, what a
    fresh one gives (plans in either order, certificates with their corner values)."""
    built, checker, planner, box, plans, certs = tiny
    other = credible_box({"q_gen": Beta(5, 50), "q_agg": Beta(4, 30)}, 0.9)
    for mode in ("safety", "penalty"):  # the other box first: the kept optimum must be replaced
        planner.certify(planner.plan(other, mode=mode))
    fresh = RobustPlanner(built, checker, stopping=planner.stopping)
    for order in (("penalty", "safety"), ("safety", "penalty")):
        for mode in order:
            a, b = planner.plan(box, mode=mode), fresh.plan(box, mode=mode)
            assert np.array_equal(a.rows, b.rows) and np.array_equal(a.rows, plans[mode].rows)
            assert (a.safety, a.cost, a.max_safety) == (b.safety, b.cost, b.max_safety)
            assert (a.safety, a.cost, a.max_safety) == (plans[mode].safety, plans[mode].cost, plans[mode].max_safety)
            ca, cb = _without_seconds(planner.certify(a)), _without_seconds(fresh.certify(b))
            assert ca == cb == _without_seconds(certs[mode])


@pytest.fixture(scope="module")
def robust_run(tmp_path_factory):
    import json
    import subprocess
    import sys

    from tests.support import write_scenario

    tmp_path = tmp_path_factory.mktemp("verify_robust")
    path = write_scenario(
        tmp_path,
        **TINY_GRID,
        threshold=0.9,
    )
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "twinguard",
            "verify",
            str(path),
            "--estimator",
            "robust",
            "--credibility",
            "0.9",
            "-o",
            str(tmp_path / "run"),
            "--json",
            "--no-html",
            "-q",
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode in (0, 1, 3), out.stderr
    return tmp_path, out, json.loads(out.stdout)


def test_the_robust_report_follows_its_schema(robust_run):
    from twinguard.verifier.core.validate import validate

    validate(robust_run[2])


def test_verify_robust_reports_the_box_and_the_worst_case_next_to_the_point_results(robust_run):
    tmp_path, out, r = robust_run
    region = r["region"]
    assert region["mass"] == pytest.approx(0.9) and set(region["parameters"]) == {"q_gen", "q_agg"}
    for name, (lo, hi) in region["parameters"].items():
        assert 0 < lo < r["estimates"][name]["value"] < hi < 1
        assert r["estimates"][name]["estimator"] == "cvar"  # the point results beside the box: CVaR's
    ws, wc = r["results"]["worst_case_safety"], r["results"]["worst_case_cost"]
    assert ws["lower"] <= ws["value"] <= ws["upper"] and wc["lower"] <= wc["value"] <= wc["upper"]
    rb = r["robust"]
    assert (
        r["safety_verdict"]
        == rb["verdict"]
        == ("holds" if ws["lower"] >= 0.9 else "violated" if ws["upper"] < 0.9 else "inconclusive")
    )
    assert rb["cvar_plan"]["cost_at_estimates"]["value"] == pytest.approx(
        r["results"]["scheduler_cost"]["value"], rel=1e-6
    )
    assert rb["price_of_robustness"]["at_estimates"] >= -1e-6  # the CVaR plan is the cheapest at its point
    assert rb["storm_interval"]["ok"] and (tmp_path / "run" / "scheduler_robust.json").is_file()
    assert out.returncode == {"holds": 0, "violated": 1, "inconclusive": 3}[r["verdict"]]


def test_the_robust_report_pages_show_the_box_and_both_plans(robust_run):
    from html import unescape

    from twinguard.reports import render_run

    tmp_path, _, r = robust_run
    run = tmp_path / "run"
    render_run(run, html=True, md=True)
    page, md = unescape((run / "report.html").read_text()), (run / "report.md").read_text()
    assert 'id="robust"' in page and "## Robust plan over the credible box" in md
    rb = r["robust"]
    for name, (lo, hi) in r["region"]["parameters"].items():
        assert f"{lo:.6f}" in page and f"{hi:.6f}" in page
    for plan in (rb["plan"], rb["cvar_plan"]):
        assert f"{plan['worst_case_safety']['lower']:.6f}" in page
        assert f"{plan['worst_case_safety']['lower']:.6f}" in md
    assert ("both bounds proven" if rb["certificate"]["proven"] else "NOT proven") in page
