"""The monitor's robust plan at one state: the credible box of the current posteriors (it shrinks as
they concentrate), the certified worst-case bounds in the step's record, and Storm on the flown
plan's induced chain at the box's worst corner within them."""

from __future__ import annotations

import numpy as np
import pytest

from tests.support import TINY_GRID, scenario_toml
from twinguard.generator import parse_scenario
from twinguard.verifier import storm
from twinguard.verifier.core.errors import UsageError
from twinguard.verifier.core.risk import Beta
from twinguard.verifier.monitor.model import MissionModel
from twinguard.verifier.monitor.plan import plan_at, robust_planner
from twinguard.verifier.monitor.settings import MissionSettings

WIDE = {"q_gen": Beta(3, 60), "q_agg": Beta(3, 25)}
NARROW = {"q_gen": Beta(30, 600), "q_agg": Beta(30, 250)}


@pytest.fixture(scope="module")
def mm(tmp_path_factory):
    folder = tmp_path_factory.mktemp("robust_monitor")
    s = parse_scenario(
        scenario_toml(
            **TINY_GRID,
        ),
        str(folder / "t.toml"),
    )
    return MissionModel(s, folder / "work")


def _settings(mode="penalty", threshold=0.9):
    return MissionSettings(
        estimator="robust",
        credibility=0.9,
        threshold=threshold,
        mode=mode,
        steps=40,
        sensing="exact",
        true_q={"q_gen": 0.05, "q_agg": 0.1},
    )


def _storm_at(mm, rows, q, s):
    mdp = storm.with_initial_state(mm.built.instantiate(q), s)
    sched = storm.set_choices(mm.checker.scheduler(mdp, "min_cost"), rows - mm.groups[:-1])
    dtmc = storm.induced(mdp, sched, what="applying the robust plan")
    return mm.checker.safety(dtmc, dtmc=True, stopping=True), mm.checker.value(dtmc, "dtmc_cost")


@pytest.mark.parametrize("mode", ["penalty", "constrained"])
def test_each_step_records_the_box_and_the_certified_bounds(mm, mode):
    rng = np.random.default_rng(0)
    plans = {
        k: plan_at(mm, mm.init, {}, _settings(mode), rng, posteriors=post)
        for k, post in (("wide", WIDE), ("narrow", NARROW))
    }
    for k, plan in plans.items():
        rec = plan.record["plan"]
        assert rec["route"] == "robust" and rec["certificate_ok"] and rec["robust"]["proven"]
        region = rec["region"]["parameters"]
        assert set(region) == {"q_gen", "q_agg"} and rec["region"]["mass"] >= 0.9 - 1e-9
        for b in (rec["safety"], rec["expected_cost_to_go"]):
            assert b["lower"] <= b["value"] <= b["upper"]
        assert rec["verdict"] == (
            "holds" if rec["safety"]["lower"] >= 0.9 else "violated" if rec["safety"]["upper"] < 0.9 else "inconclusive"
        )
        if rec["verdict"] == "holds":
            assert rec["alert"] is None
        else:
            assert rec["policy"] == "max_safety" and rec["alert"]["kind"] in ("no_safe_scheduler", "inconclusive")
        assert plan.choice == plan.rows[mm.init] and mm.groups[mm.init] <= plan.choice < mm.groups[mm.init + 1]
        worst = {n: hi for n, (lo, hi) in region.items()}  # the model is monotone in q
        safety, cost = _storm_at(mm, plan.rows, worst, mm.init)
        assert safety.upper >= rec["safety"]["lower"] and cost.lower <= rec["expected_cost_to_go"]["upper"]
    w, n = (plans[k].record["plan"]["region"]["parameters"] for k in ("wide", "narrow"))
    for name in w:  # the box shrinks as the posterior concentrates
        assert n[name][1] - n[name][0] < w[name][1] - w[name][0]
    assert plans["narrow"].record["plan"]["safety"]["lower"] >= plans["wide"].record["plan"]["safety"]["lower"] - 1e-9
    assert robust_planner(mm) is robust_planner(mm)  # set up once per mission model


def test_an_unreachable_threshold_flies_the_robust_safest_plan_with_an_alert(mm):
    plan = plan_at(mm, mm.init, {}, _settings("penalty", threshold=0.9999), np.random.default_rng(0), posteriors=WIDE)
    rec = plan.record["plan"]
    assert rec["policy"] == "max_safety" and rec["verdict"] != "holds"
    assert rec["alert"]["kind"] in ("no_safe_scheduler", "inconclusive") and "credible box" in rec["alert"]["message"]


def test_robust_without_posteriors_is_an_error(mm):
    with pytest.raises(UsageError, match="credible box"):
        plan_at(mm, mm.init, {}, _settings(), np.random.default_rng(0))
