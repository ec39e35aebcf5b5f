"""verify answers the question it says it answers (issue 14, items 3, 4, 6, 7, 8, 16): the generated
files carry the scenario's settings, user properties do not change the safety headline and say
which operator was checked, penalty mode points at constrained mode, the constrained policy map is
the constrained scheduler's, and property files are checked property by property."""

import json
import math

import pytest
from click.testing import CliRunner

from tests.support import write_scenario
from twinguard.verifier.cli import main
from twinguard.verifier.core.bounds import compare


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def report_of(folder):
    return json.loads((folder / "report.json").read_text())


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A small scenario whose cheapest plan is not its safest (a low failure cost)."""
    root = tmp_path_factory.mktemp("questions")
    return write_scenario(
        root,
        name="q",
        width=3,
        height=3,
        failure_level=3,
        failure_cost=60,
        prior_gen=(2, 30),
        prior_agg=(2, 6),
        threshold=0.6,
        estimator="worst",
    ), root


@pytest.fixture(scope="module")
def penalty(tiny):
    scenario, root = tiny
    out = root / "penalty"
    r = run("verify", scenario, "--threshold", "0", "--out", out)
    assert r.exit_code == 0, r.output
    res = report_of(out)["results"]
    gap = (res["scheduler_safety"]["upper"], res["max_safety"]["lower"])
    assert gap[1] - gap[0] > 1e-3, f"the scenario must have a cheaper, less safe plan: {gap}"
    return res, (gap[0] + gap[1]) / 2


# -- item 3: the generated .props carries the scenario's settings --------------------------------


def test_generated_files_verify_like_the_scenario(tiny):
    scenario, root = tiny
    a, gen, b = root / "a", root / "gen", root / "b"
    ra = run("verify", scenario, "--out", a)
    assert run("generate", scenario, "-o", gen).exit_code == 0
    rb = run("verify", gen / "q.prism", "--out", b)
    assert ra.exit_code == rb.exit_code, (ra.output, rb.output)
    A, B = report_of(a), report_of(b)
    assert A["threshold"] == B["threshold"] == 0.6
    assert {k: e["value"] for k, e in A["estimates"].items()} == {k: e["value"] for k, e in B["estimates"].items()}
    for key in ("max_safety", "min_cost", "scheduler_safety", "scheduler_cost"):
        assert A["results"][key] == B["results"][key], key
    assert A["verdict"] == B["verdict"] and A["safety_verdict"] == B["safety_verdict"]
    assert B["settings"]["taken"] == ["threshold", "q_gen", "q_agg"]
    assert A["settings"] is None


def test_verify_folder_props_records_the_estimates_used(tiny):
    scenario, root = tiny
    out, again = root / "map", root / "map-again"
    assert run("verify", scenario, "--estimator", "map", "--threshold", "0.5", "--out", out).exit_code in (0, 1)
    first = report_of(out)
    run("verify", out / "q.prism", "--out", again)
    second = report_of(again)
    assert second["threshold"] == 0.5
    assert {k: e["value"] for k, e in second["estimates"].items()} == {
        k: e["value"] for k, e in first["estimates"].items()
    }
    assert second["results"]["min_cost"] == first["results"]["min_cost"]


def test_options_override_the_props_settings(tiny):
    scenario, root = tiny
    gen, out = root / "gen2", root / "override"
    run("generate", scenario, "-o", gen)
    run("verify", gen / "q.prism", "--threshold", "0.25", "--q-gen", "0.2", "--out", out)
    r = report_of(out)
    assert r["threshold"] == 0.25
    assert r["estimates"]["q_gen"]["value"] == 0.2
    assert r["settings"]["taken"] == ["q_agg"]


# -- item 4: a PRISM file has no priors ----------------------------------------------------------


def test_prism_file_without_values_says_it_has_no_priors(tiny):
    scenario, root = tiny
    gen = root / "bare"
    run("generate", scenario, "-o", gen)
    (gen / "q.props").unlink()
    r = run("verify", gen / "q.prism", "--out", root / "bare-out")
    assert r.exit_code == 2
    assert "no priors" in r.output and "--param q_gen=Q" in r.output and "--q-gen" in r.output
    assert "--posterior" in r.output and "estimator 'fixed'" not in r.output


# -- item 6: user properties have their own lines; the headline is about safety ------------------


def test_a_user_property_does_not_flip_the_safety_headline(tiny):
    scenario, root = tiny
    out = root / "prop"
    r = run("verify", scenario, "--threshold", "0", "--property", 'P>=0.9 [F "goal"]', "--out", out)
    rep = report_of(out)
    p = rep["properties"][0]
    assert p["checked"] == 'Pmin=? [F "goal"]' and "every scheduler" in p["meaning"]
    assert p["verdict"] == compare(p["lower"], p["upper"], ">=", 0.9)
    assert rep["safety_verdict"] == "holds"
    assert rep["verdict_line"].startswith("Verdict: HOLDS")
    assert rep["properties_verdict"] == p["verdict"]
    assert rep["verdict"] == ("holds" if p["verdict"] == "holds" else p["verdict"])
    assert r.exit_code == {"holds": 0, "violated": 1, "inconclusive": 3}[rep["verdict"]]
    assert "Pmin=? [F \"goal\"]" in r.output and "every scheduler" in r.output
    if p["verdict"] != "holds":
        assert rep["properties_line"].startswith(f"Properties: {p['verdict'].upper()}")
        assert "Properties:" in r.output


def test_a_property_with_min_or_max_is_checked_as_written(tiny):
    scenario, root = tiny
    out = root / "pmax"
    run("verify", scenario, "--property", 'Pmax>=0.5 [F "goal"]', "--out", out)
    p = report_of(out)["properties"][0]
    assert p["checked"] == 'Pmax=? [F "goal"]' and "every scheduler" not in p["meaning"]
    assert "maximum over all schedulers" in p["meaning"]


# -- item 7: penalty mode points at constrained mode ---------------------------------------------


def test_penalty_violation_points_at_constrained_mode(tiny, penalty):
    scenario, root = tiny
    _, between = penalty
    out = root / "hint"
    r = run("verify", scenario, "--threshold", repr(between), "--out", out)
    rep = report_of(out)
    assert r.exit_code == 1 and rep["safety_verdict"] == "violated"
    assert "--mode constrained" in rep["hint"] and "--mode constrained" in r.output
    out2 = root / "hint-constrained"
    r2 = run("verify", scenario, "--threshold", repr(between), "--mode", "constrained", "--out", out2)
    assert r2.exit_code == 0, r2.output  # the question the hint names has the answer yes
    assert report_of(out2)["hint"] is None


def test_no_hint_when_nothing_can_meet_the_threshold(tiny, penalty):
    scenario, root = tiny
    res, _ = penalty
    out = root / "nohint"
    r = run("verify", scenario, "--threshold", repr(min(1.0, res["max_safety"]["upper"] + 1e-3)), "--out", out)
    assert r.exit_code == 1 and report_of(out)["hint"] is None


# -- item 8: the constrained report's policy map is the constrained scheduler's ------------------


def test_constrained_policy_map_is_the_randomised_scheduler(tiny, penalty):
    scenario, root = tiny
    _, between = penalty
    out = root / "constrained"
    run("verify", scenario, "--threshold", repr(between), "--mode", "constrained", "--out", out)
    rep = report_of(out)
    pmap = json.loads((out / rep["policy_map"]).read_text())
    sched = json.loads((out / "scheduler_constrained.json").read_text())
    assert pmap["objective"] == "constrained" == rep["scheduler"]["objective"]
    # every state the constrained scheduler reaches: the map's action is its most probable action,
    # and where it randomises the map lists the same distribution
    names = sched["variables"][:-1]
    assert pmap["variables"][:-1] == names
    rows = {tuple(r[:-1]): (i, r[-1]) for i, r in enumerate(pmap["states"])}
    mixed = {i: d for i, d in pmap["mixed"]}
    checked = 0
    for r in sched["states"]:
        dist = r[-1]
        if tuple(r[:-1]) not in rows:  # a stop/goal state: no decision
            continue
        i, action = rows[tuple(r[:-1])]
        assert dist[action] == max(dist.values())
        if len(dist) > 1:
            assert mixed[i] == pytest.approx(dist)
        checked += 1
    assert checked > 0
    # between the cheapest and the safest plan the optimum mixes them (a randomised scheduler)
    assert pmap["kind"] == sched["kind"] == "memoryless randomised" and pmap["mixed"]


# -- item 16: --property FILE ---------------------------------------------------------------------


def test_property_file_checks_every_property_by_its_name(tiny):
    scenario, root = tiny
    gen, out = root / "pf", root / "pf-out"
    run("generate", scenario, "-o", gen)
    mine = gen / "mine.props"
    mine.write_text('// mine\nconst double p = 0.5;\n"reach": P>=p [ F "goal" ];\nPmax=? [ F "crash" ];\n')
    r = run("verify", gen / "q.prism", "--property", gen / "q.props", "--property", mine, "--out", out)
    assert r.exit_code in (0, 1), r.output
    rep = report_of(out)
    by = {p["property"]: p for p in rep["properties"]}
    assert list(by) == ['q.props:"max_safety"', 'q.props:"min_cost"', 'mine.props:"reach"', "mine.props#2"]
    for key, name in (('q.props:"max_safety"', "max_safety"), ('q.props:"min_cost"', "min_cost")):
        mine_b, ours = by[key], rep["results"][name]
        assert mine_b["lower"] <= ours["upper"] and ours["lower"] <= mine_b["upper"]  # the same value
        assert mine_b["verdict"] is None
    reach = by['mine.props:"reach"']
    assert reach["bound"] == 0.5 and reach["verdict"] == compare(reach["lower"], reach["upper"], ">=", 0.5)
    assert math.isfinite(by["mine.props#2"]["value"])


@pytest.mark.parametrize(
    "text, where, words",
    [
        ('Pmax=? [ F "nolabel" ];\n', ":1:", 'the label "nolabel"'),
        ('// one\n\nPmin=? [F "goal"];\nR{"x"}min=? [ F "goal" ];\n', ":4:", 'reward structure "x"'),
        ('Pmax=? [ F "goal" ;\n', ":1:19:", "invalid property"),
        ("// nothing here\n", ":", "holds no property"),
    ],
)
def test_broken_property_files_name_file_and_line(tiny, text, where, words):
    scenario, root = tiny
    bad = root / "bad.props"
    bad.write_text(text)
    r = run("verify", scenario, "--property", bad, "--out", root / "bad-out")
    assert r.exit_code == 2
    assert f"bad.props{where}" in r.output and words in r.output and "Traceback" not in r.output


def test_missing_property_file_is_an_input_error(tiny):
    scenario, root = tiny
    r = run("verify", scenario, "--property", root / "nothere.props", "--out", root / "missing-out")
    assert r.exit_code == 2 and "no such properties file" in r.output


def test_a_reward_property_must_name_its_structure_when_there_are_several(tiny):
    scenario, root = tiny
    r = run("verify", scenario, "--property", 'Rmin=? [F "done"]', "--out", root / "unnamed-reward")
    assert r.exit_code == 2
    assert "does not name its reward structure" in r.output and 'R{"cost"}' in r.output
