"""Constrained planning: minimum expected cost subject to P[!crash U goal] >= p."""

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, assume, given, reject, settings
from hypothesis import strategies as st

from tests.support import random_mdp_prism, valid
from twinguard.verifier.cli import main
from twinguard.verifier.core.errors import ModelError
from twinguard.verifier.planning import Checker, Solver, constrained, schedulers
from twinguard.verifier.planning.constrained import MULTI_ABS
from twinguard.verifier.storm import build

DATA = Path(__file__).parent / "data"
# derandomised: the same 30 models at every run, so the default suite stays bounded (some random
# models make a Storm call run for minutes; see the closing note of issue 13)
SETTINGS = dict(
    max_examples=30,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


@st.composite
def random_mdps(draw):
    """Random stopping MDPs: every action leaks to goal or crash, so every policy ends."""
    n = draw(st.integers(1, 6))
    actions = []
    for s in range(n):
        acts = []
        for _ in range(draw(st.integers(1, 3))):
            targets = draw(st.lists(st.integers(0, n + 1), min_size=1, max_size=3, unique=True))
            weights = {t: draw(st.integers(1, 9)) for t in targets}
            leak = draw(st.sampled_from([n, n + 1]))
            weights[leak] = weights.get(leak, 0) + draw(st.integers(1, 4))
            acts.append((weights, draw(st.integers(0, 9))))
        actions.append(acts)
    return n, actions


def _solve(tmp_path, n, actions, p_fraction):
    path = tmp_path / "random.prism"
    path.write_text(random_mdp_prism(None, n, actions))
    built = build(path)
    mdp = built.model
    checker = Checker(built.program)
    analysis = checker.analyse(mdp, 0.5)
    pmax = analysis.max_safety
    p = p_fraction * pmax.value if p_fraction <= 1 else min(1.0, pmax.value + (p_fraction - 1))
    solver = Solver(mdp, built.program, checker.spec)
    res = solver.solve(p, pmax=pmax, use_lp=True)
    # every policy it reports, written as verify writes it, follows the scheduler schema
    for name, pol in (("optimal", res.optimal), ("deterministic", res.deterministic), ("safest", res.safest)):
        if pol is not None:
            path = tmp_path / f"scheduler_{name}.json"
            doc, _ = schedulers.policy_document(
                solver.pm, pol, mdp, built.program, built.variables, path.name, objective=name
            )
            schedulers.write_document(path, doc)
            doc = valid(path)
            assert all(row[-1] for row in doc["states"])  # a distribution at every state it reaches
    return analysis, res, p


@settings(**SETTINGS)
@given(model=random_mdps(), frac=st.sampled_from([0.0, 0.5, 0.9, 0.99, 0.999, 1.0, 1.01, 1.2]))
def test_lp_multi_and_certified_scheduler_agree(tmp_path, model, frac):
    """Where twinguard answers, the LP, Storm's multi() and the certified scheduler agree. A model
    twinguard refuses for a value without sound bounds (Storm's sound engine leaves some values
    unbounded; on a chain's expected cost twinguard certifies its own bounds, elsewhere it refuses,
    naming the property) is no counterexample; nor does a multi() Storm cannot finish within 10 s
    decide anything here (then no multi value is compared)."""
    n, actions = model
    saved = constrained.MULTI_TIMEOUT
    constrained.MULTI_TIMEOUT = 10.0
    try:
        analysis, res, p = _solve(tmp_path, n, actions, frac)
    except ModelError as e:
        if "without sound bounds" not in str(e):
            raise
        reject()
    finally:
        constrained.MULTI_TIMEOUT = saved
    pmax = analysis.max_safety
    # infeasibility is detected exactly when Pmax < p (up to Storm's sound bounds)
    if pmax.upper < p - 1e-12:
        assert not res.feasible and res.optimal is None
        return
    if pmax.lower >= p + 1e-9:
        assert res.feasible
    assume(res.feasible)
    assert res.certificate.ok, [c for c in res.certificate.checks if not c["ok"]]
    opt = res.optimal
    storm = res.checked["optimal"]
    assert storm["safety"]["upper"] >= p - 1e-9  # the re-checked safety meets p
    slack = 1e-9 * max(1.0, opt.cost)
    assert storm["cost"]["lower"] - slack <= opt.cost <= storm["cost"]["upper"] + slack  # Storm's bounds hold it
    assert res.lp["solved"]
    assert res.lp["value"] == pytest.approx(opt.cost, rel=1e-6, abs=1e-9)  # LP = certified optimum
    if res.multi_value is not None:
        assert res.multi_value == pytest.approx(res.lp["value"], rel=1e-6, abs=MULTI_ABS)  # LP = Storm multi()
    # the deterministic vertex meets p and costs at least the optimum
    assert res.deterministic.safety >= p - 1e-9 and res.deterministic.cost >= opt.cost - 1e-9
    # the min-cost scheduler is feasible whenever it meets p: then the optimum costs no more than it
    if analysis.scheduler_safety.lower >= p:
        assert opt.cost <= analysis.min_cost.upper + 1e-9


# the HiGHS LP finds a cheaper optimum than the vertex search (a weighted-sum vertex off the front);
# found by a random search over small models once the re-check decided probability 1 on the graph
LP_WINS = random_mdp_prism(
    None,
    2,
    [
        [({0: 1, 1: 2}, 0)],
        [({1: 2, 2: 4, 3: 4}, 2), ({2: 2, 1: 1, 0: 2}, 2)],
    ],
)


def test_the_lp_policy_has_a_distribution_at_every_state(tmp_path):
    """Issue 24, item 9: where the LP's policy replaced the vertex mixture, scheduler_constrained.json
    held {} at the states the LP's occupation measure never visits (goal and crash), and evaluate
    and the schema refused the file verify had just written."""
    model = tmp_path / "lp.prism"
    model.write_text(LP_WINS)
    out = tmp_path / "out"
    r = CliRunner().invoke(
        main, ["verify", str(model), "--mode", "constrained", "--threshold", "0.5", "--out", str(out)]
    )
    assert r.exit_code in (0, 3), r.output
    report = valid(out / "report.json")
    assert report["constrained"]["lp"].get("replaced_vertex_mixture")  # the path of the defect
    doc = valid(out / "scheduler_constrained.json")
    assert all(row[-1] for row in doc["states"]) and doc["source"] == "HiGHS occupation-measure LP policy"
    for name in ("scheduler_constrained_deterministic.json", "scheduler_max_safety.json", "scheduler_min_cost.json"):
        valid(out / name)
    r = CliRunner().invoke(main, ["evaluate", str(out / "scheduler_constrained.json"), "--model", str(model), "--json"])
    assert r.exit_code == 0, r.output
    assert valid(json.loads(r.stdout))["safety"]["value"] == pytest.approx(0.5)


def test_almost_sure_threshold(tmp_path):
    # state 0: "safe" reaches the goal surely for 5, "risky" costs 1 with a 10 % crash
    path = tmp_path / "as.prism"
    path.write_text(random_mdp_prism(None, 1, [[({1: 1}, 5), ({1: 9, 2: 1}, 1)]]))
    built = build(path)
    checker = Checker(built.program)
    a = checker.analyse(built.model, 1.0)
    assert a.max_safety.value == 1.0
    res = Solver(built.model, built.program, checker.spec).solve(1.0, pmax=a.max_safety, use_lp=True)
    assert res.feasible and res.certificate.ok
    assert res.optimal.cost == pytest.approx(5.0) and res.checked["optimal"]["safety"]["lower"] == 1.0
    assert res.lp["value"] == pytest.approx(5.0)
    # at p = 0.95 the optimum randomises: half safe, half risky
    res = Solver(built.model, built.program, checker.spec).solve(0.95, pmax=a.max_safety, use_lp=True)
    assert res.optimal.cost == pytest.approx(3.0, rel=1e-6) and not res.optimal.deterministic
    assert res.deterministic.cost == pytest.approx(5.0)


@pytest.fixture(scope="module")
def default_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("constrained")
    runs = {}
    for mode in ("penalty", "constrained"):
        r = CliRunner().invoke(
            main, ["verify", "--mode", mode, "--threshold", "0.9", "--json", "--out", str(out / mode)]
        )
        runs[mode] = (r.exit_code, json.loads(r.stdout), out / mode)
    return runs


def test_constrained_is_no_dearer_than_penalty_when_both_meet_p(default_runs):
    _, pen, _ = default_runs["penalty"]
    code, con, _ = default_runs["constrained"]
    assert con["verdict"] == "holds" and code == 0
    assert pen["results"]["scheduler_safety"]["lower"] >= 0.9
    assert con["constrained"]["optimal"]["cost"] <= pen["results"]["scheduler_cost"]["upper"] + 1e-9
    assert con["certificate"]["ok"]


def test_constrained_report_and_randomised_scheduler(tmp_path):
    r = CliRunner().invoke(
        main, ["verify", "--mode", "constrained", "--threshold", "0.947", "--json", "--out", str(tmp_path)]
    )
    report = json.loads(r.stdout)
    c = report["constrained"]
    assert r.exit_code == 0 and report["verdict"] == "holds"
    assert c["multi_value"] == pytest.approx(c["optimal"]["cost"], rel=1e-6)
    assert c["optimal"]["storm"]["safety"]["lower"] >= 0.947
    assert c["deterministic"]["gap"] >= 0 and c["deterministic"]["safety"] >= 0.947
    costs = [q["cost"] for q in c["pareto"]]
    safeties = [q["safety"] for q in c["pareto"]]
    assert safeties == sorted(safeties) and costs == sorted(costs) and len(c["pareto"]) >= 3
    doc = json.loads(Path(report["scheduler"]["path"]).read_text())
    assert doc["kind"] == "memoryless randomised"
    dists = [row[-1] for row in doc["states"]]
    assert all(abs(sum(d.values()) - 1) < 1e-9 for d in dists)
    assert any(len(d) > 1 for d in dists)


def test_infeasible_threshold_reports_the_safest_scheduler(tmp_path):
    r = CliRunner().invoke(
        main, ["verify", "--mode", "constrained", "--threshold", "0.99", "--json", "--out", str(tmp_path)]
    )
    report = json.loads(r.stdout)
    assert r.exit_code == 1 and report["verdict"] == "violated"
    c = report["constrained"]
    assert not c["feasible"] and c["optimal"] is None
    assert c["safest"]["safety"] == pytest.approx(report["results"]["max_safety"]["value"], rel=1e-6)
    assert report["scheduler"]["objective"] == "max_safety"
    assert "no scheduler meets" in report["verdict_line"]


def _cli(*args):
    """(exit code, stdout -- the JSON -- with --json, else everything printed: messages go to stderr)."""
    r = CliRunner().invoke(main, [str(a) for a in args])
    return r.exit_code, (r.stdout if "--json" in args else r.output)


def test_p_one_when_the_min_cost_scheduler_is_already_safe(tmp_path):
    # crash unreachable: every scheduler is safe; the optimum at p = 1 is the plain min cost (1 + 1)
    path = tmp_path / "safe.prism"
    path.write_text(random_mdp_prism(None, 2, [[({1: 1}, 1), ({1: 1}, 30)], [({2: 1}, 1), ({2: 1}, 7)]]))
    code, out = _cli("verify", path, "--mode", "constrained", "--threshold", "1", "--json", "--out", tmp_path / "o")
    report = json.loads(out)
    assert code == 0 and report["verdict"] == "holds"
    assert report["constrained"]["optimal"]["cost"] == pytest.approx(2.0)
    assert report["constrained"]["optimal"]["cost"] <= report["results"]["min_cost"]["upper"] + 1e-9


@pytest.mark.parametrize(
    "text,fragment",
    [
        # a zero-cost loop that never ends
        (
            "mdp\nmodule m\n s : [0..3] init 0;\n [loop] s=0 -> (s'=0);\n [go] s=0 -> 0.5:(s'=1) + 0.5:(s'=2);\n"
            " [stop] s>0 -> true;\nendmodule\nrewards \"cost\"\n [go] true : 1;\nendrewards\n"
            "label \"goal\" = s=1;\nlabel \"crash\" = s=2;\n",
            "zero-reward loop",
        ),  # Storm gives Rmin no bounds
        # the initial state is the goal
        (
            "mdp\nmodule m\n s : [0..1] init 0;\n [stop] true -> true;\nendmodule\nrewards \"cost\"\n [stop] true : 0;\n"
            "endrewards\nlabel \"goal\" = s=0;\nlabel \"crash\" = s=1;\n",
            "nothing to plan",
        ),
        # "done" is more than goal | crash
        (
            "mdp\nmodule m\n s : [0..3] init 0;\n [go] s=0 -> 0.5:(s'=1) + 0.5:(s'=3);\n [on] s=3 -> (s'=1);\n"
            " [stop] s=1 | s=2 -> true;\nendmodule\nrewards \"cost\"\n [go] true : 1;\nendrewards\n"
            "label \"goal\" = s=1;\nlabel \"crash\" = s=2;\nlabel \"done\" = s>0;\n",
            "exactly goal | crash",
        ),
    ],
)
def test_models_outside_the_constrained_formulation_are_refused(tmp_path, text, fragment):
    path = tmp_path / "m.prism"
    path.write_text(text)
    code, out = _cli("verify", path, "--mode", "constrained", "--threshold", "0.4", "--out", tmp_path / "o")
    assert code == 2 and fragment in out, out


# The default model's Pmax at its prior estimates has the sound bounds [0.94835252134, 0.94835262464]:
# a threshold between them is on the boundary, where multi() is not asked. (It was 0.9483525 while
# the bounds were wider; once they tightened that p fell below the lower bound, multi() was asked
# and the test waited out its 120 s time limit. The asserts below now say so at once.)
BOUNDARY_P = "0.94835257"


def test_unconfirmed_optimality_is_inconclusive(tmp_path):
    # p inside Pmax's sound bounds on a model too large for the LP: multi() is not asked
    code, out = _cli("verify", "--mode", "constrained", "--threshold", BOUNDARY_P, "--json", "--out", tmp_path)
    report = json.loads(out)
    pmax, lp = report["results"]["max_safety"], report["constrained"]["lp"]
    assert pmax["lower"] <= float(BOUNDARY_P) <= pmax["upper"], f"p is off the boundary {pmax}: move BOUNDARY_P"
    assert "not asked on the boundary" in lp["multi_note"] and not lp["solved"], lp
    assert lp["optimality_confirmed"] is False
    assert report["verdict"] in ("inconclusive", "violated") and code in (1, 3)
