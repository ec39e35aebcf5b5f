"""``verify --exact`` (issue 24, item 18): rational arithmetic end to end. On small random MDPs the
exact values equal an independent computation in fractions (every deterministic policy's chain
solved with Python's Fraction) and lie within the float run's sound bounds; the verdict is decided
on the exact safety (never inconclusive); combinations that are not exact, and models above the
limit, are refused with the reason; the API takes the option; the default report has no exact field."""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.planning.test_methods import CYCLIC, EXACT
from tests.support import valid
from twinguard import verify
from twinguard.testing import parametric_mdps
from twinguard.verifier.cli import main
from twinguard.verifier.core.errors import LimitError, UsageError
from twinguard.verifier.core.options import MAX_EXACT_STATES
from twinguard.verifier.testing.chain import expected_reward, reach_probability

KEYS = ("max_safety", "min_cost", "scheduler_safety", "scheduler_cost", "safest_scheduler_safety")


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def _rows(mdp, point: dict[str, float], policy: tuple[int, ...]) -> list[dict[int, Fraction]]:
    """The chain of a deterministic policy (a choice index per deciding state) at the exact
    rationals of the point's doubles; goal and crash absorbing."""
    rows = []
    for s, k in enumerate(policy):
        c = mdp.choices[s][k]
        x = Fraction(point[c.parameter]) if c.parameter else Fraction(0)
        rows.append({t: a + b * x for t in c.successors for a, b in [c.probability(t)] if a + b * x})
    return rows + [{}, {}]


def _policy_values(mdp, point, policy) -> tuple[Fraction, Fraction]:
    rows = _rows(mdp, point, policy)
    safety = reach_probability(rows, {mdp.goal}, {mdp.crash}, 0, method="exact").exact
    costs = [Fraction(mdp.choices[s][k].cost) for s, k in enumerate(policy)] + [Fraction(0)] * 2
    cost = expected_reward(rows, costs, {mdp.goal, mdp.crash}, 0, method="exact").exact
    assert safety is not None and cost is not None
    return safety, cost


def _scheduler_policy(result, mdp) -> tuple[int, ...]:
    """The exported min-cost scheduler as choice indices (its action names a0, a1, ...)."""
    doc = result.schedulers["scheduler.json"].document
    actions = {row[0]: row[-1] for row in doc["states"]}
    return tuple(int(actions[s][1:]) if s in actions else 0 for s in range(mdp.states))


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    mdp=parametric_mdps(max_states=4, max_actions=2),
    values=st.lists(st.floats(0.01, 0.99), min_size=2, max_size=2),
    threshold=st.floats(0.05, 0.95),
)
def test_exact_values_equal_a_fraction_computation_and_lie_within_the_float_bounds(tmp_path, mdp, values, threshold):
    path = mdp.write(tmp_path)
    every = dict(zip(("p", "q"), values))  # a choice may name a parameter its probabilities ignore
    point = {p: every[p] for p in mdp.parameters}
    exact = verify(path, values=point, threshold=threshold, exact=True, properties=())
    plain = verify(path, values=point, threshold=threshold)
    report = exact.to_json()
    assert report["exact"] is True and report["verdict"] in ("holds", "violated")
    got = {k: Fraction(report["results"][k]["exact"]) for k in KEYS}
    policies = list(itertools.product(*(range(len(cs)) for cs in mdp.choices)))
    values_of = {pol: _policy_values(mdp, every, pol) for pol in policies}
    assert got["max_safety"] == max(v[0] for v in values_of.values())
    assert got["min_cost"] == min(v[1] for v in values_of.values())
    safety, cost = values_of[_scheduler_policy(exact, mdp)]
    assert (got["scheduler_safety"], got["scheduler_cost"]) == (safety, cost)
    assert report["verdict"] == ("holds" if safety >= Fraction(threshold) else "violated")
    float_results = plain.to_json()["results"]
    for k in KEYS:
        b, x = float_results[k], got[k]
        assert Fraction(b["lower"]) <= x <= Fraction(b["upper"]), (k, b, x)
        r = report["results"][k]  # the float rounding of the exact value, outwards
        assert Fraction(r["lower"]) <= x <= Fraction(r["upper"]) and r["value"] == float(x)
        assert r["upper"] in (r["lower"], math.nextafter(r["lower"], math.inf))
    assert report["certificate"]["ok"]


def test_the_verdict_is_decided_on_the_exact_value(tmp_path):
    """At thresholds within a rounding of the exact safety 51/98 the verdict is holds or violated
    as the rationals compare, where the float bounds would straddle."""
    path = tmp_path / "cyclic.prism"
    path.write_text(CYCLIC)
    safety = Fraction(51, 98)
    v = float(safety)
    for t in (math.nextafter(v, 0), v, math.nextafter(v, 1)):
        report = verify(path, threshold=t, exact=True).to_json()
        assert report["results"]["scheduler_safety"]["exact"] == "51/98"
        assert report["verdict"] == ("holds" if safety >= Fraction(t) else "violated"), t
        assert report["results"]["min_cost"]["exact"] == str(EXACT["min_cost"])


def test_the_cli_writes_the_exact_values_and_the_default_report_has_none(tmp_path):
    path = tmp_path / "cyclic.prism"
    path.write_text(CYCLIC)
    r = run("verify", path, "--threshold", "0.5", "--exact", "--out", tmp_path / "e", "--no-html", "--no-explain")
    assert r.exit_code == 0, r.output
    report = valid(tmp_path / "e" / "report.json")
    assert report["exact"] is True
    assert report["results"]["min_cost"]["exact"] == "270/49" and report["results"]["max_safety"]["exact"] == "29/32"
    assert "exactly (51/98)" in report["verdict_line"]
    api = verify(path, threshold=0.5, exact=True).to_json()
    assert api["results"] == report["results"]
    r = run("verify", path, "--threshold", "0.5", "--out", tmp_path / "f", "--no-html", "--no-explain")
    plain = valid(tmp_path / "f" / "report.json")
    assert "exact" not in plain and all("exact" not in plain["results"][k] for k in KEYS)


@pytest.mark.parametrize(
    "extra, words",
    [
        (("--mode", "constrained"), "penalty mode only"),
        (("--estimator", "robust"), "--estimator robust"),
        (("--method", "interval-iteration"), "--method interval-iteration"),
        (("--property", 'Pmax=? [F "goal"]'), "--property"),
    ],
)
def test_combinations_that_are_not_exact_are_refused(tmp_path, extra, words):
    path = tmp_path / "cyclic.prism"
    path.write_text(CYCLIC)
    target = "uav_delivery" if "robust" in extra else path
    r = run("verify", target, "--exact", *extra, "--out", tmp_path / "o")
    assert r.exit_code == 2 and "--exact" in r.output and words in r.output, r.output
    assert "Traceback" not in r.output and not (tmp_path / "o").exists()


def test_a_model_above_the_limit_is_refused_with_its_size(tmp_path):
    n = MAX_EXACT_STATES  # states 0..n: one more than the limit
    path = tmp_path / "line.prism"
    path.write_text(
        f"mdp\nmodule m\n  s : [0..{n}] init 0;\n  [go] s<{n} -> 0.5:(s'=s+1) + 0.5:(s'={n});\n"
        f"  [] s={n} -> true;\nendmodule\nlabel \"goal\" = s={n};\nlabel \"crash\" = false;\n"
        'rewards "cost"\n  [go] true : 1;\nendrewards\n'
    )
    r = run("verify", path, "--exact", "--out", tmp_path / "o")
    assert r.exit_code == 2, r.output
    assert f"{n + 1:,} states" in r.output and f"{MAX_EXACT_STATES:,}" in r.output and "--exact" in r.output
    with pytest.raises(LimitError, match="more than the"):
        verify(path, exact=True)
    with pytest.raises(UsageError, match="penalty mode only"):
        verify(path, exact=True, mode="constrained")
