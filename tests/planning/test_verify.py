"""verify as data (twinguard.verifier.planning.verify): a small parametric PRISM file through verify_prism,
with fixed values, from another state, with properties; and one tiny scenario."""

import json

import pytest

from tests.support import scenario_toml, valid
from twinguard.generator import parse_scenario
from twinguard.verifier.core import schemas
from twinguard.verifier.core.bounds import verdict_of
from twinguard.verifier.core.errors import ModelError, UsageError
from twinguard.verifier.core.runs import json_safe
from twinguard.verifier.planning import EXIT_CODES, VerifyOptions, verify_prism, verify_scenario

# "fast" crashes with the parameter p, "safe" twice with 0.1 each time; both cost 1, so the
# min-cost scheduler flies fast (cost 1 < 1.9): its safety is 1 - p, and Pmax = max(0.81, 1 - p).
# From s=1 only "safe" is left: Pmax = safety = 0.9, cost 1.
PMDP = """mdp
const double p;
module m
  s : [0..3] init 0;
  [safe] s=0 -> 0.9:(s'=1) + 0.1:(s'=3);
  [fast] s=0 -> (1-p):(s'=2) + p:(s'=3);
  [safe] s=1 -> 0.9:(s'=2) + 0.1:(s'=3);
  [stop] s>=2 -> true;
endmodule
rewards "cost"
  [safe] true : 1;
  [fast] true : 1;
endrewards
label "goal" = s=2;
label "crash" = s=3;
label "done" = s>=2;
"""

COIN = """mdp
module m
  s : [0..2] init 0;
  [go] s=0 -> 0.9:(s'=1) + 0.1:(s'=2);
  [stop] s>0 -> true;
endmodule
rewards "cost"
  [go] true : 1;
endrewards
label "goal" = s=1;
label "crash" = s=2;
"""


@pytest.fixture
def pmdp(tmp_path):
    path = tmp_path / "corridor.prism"
    path.write_text(PMDP)
    return path


def _run(path, tmp_path, **kw):
    verification = verify_prism(path, VerifyOptions(**kw))
    for written in verification.write_files(tmp_path / "out"):
        if written.suffix == ".json":
            valid(written)
    return valid(verification.report)


@pytest.mark.parametrize("p, threshold", [(0.3, 0.75), (0.3, 0.5), (0.1, 0.85), (0.1, 0.95), (0.25, 0.75)])
def test_report_with_fixed_values(pmdp, tmp_path, p, threshold):
    r = _run(pmdp, tmp_path, fixed={"p": p}, threshold=threshold)
    assert r["schema"] == schemas.REPORT == "twinguard.safety-report/1"
    assert r["model"]["parameters"] == ["p"] and r["model"]["name"] == "corridor"
    assert r["estimates"]["p"]["value"] == p and r["estimates"]["p"]["estimator"] == "fixed"
    res = r["results"]
    assert res["scheduler_safety"]["value"] == pytest.approx(1 - p, rel=1e-9)
    assert res["max_safety"]["value"] == pytest.approx(max(0.81, 1 - p), rel=1e-6)
    assert res["min_cost"]["value"] == pytest.approx(1.0, rel=1e-6)
    assert r["threshold"] == threshold and r["mode"] == "penalty"
    assert r["verdict"] == verdict_of(res["scheduler_safety"], threshold)
    # 1 - p == threshold exactly (0.25, 0.75): the bounds, widened by the rounding error, straddle p
    assert r["verdict"] == ("inconclusive" if 1 - p == threshold else "holds" if 1 - p > threshold else "violated")
    assert r["verdict_line"].startswith(f"Verdict: {r['verdict'].upper()} -- min-cost scheduler P[!crash U goal]")
    assert r["certificate"]["ok"] and r["from_state"] is None and r["properties"] == []
    assert EXIT_CODES[r["verdict"]] == {"holds": 0, "violated": 1, "inconclusive": 3}[r["verdict"]]
    json.dumps(json_safe(r), allow_nan=False)


def test_the_scheduler_is_data_until_it_is_written(pmdp, tmp_path):
    v = verify_prism(pmdp, VerifyOptions(fixed={"p": 0.3}, threshold=0.5))
    sched = v.report["scheduler"]
    assert sched["path"] == "scheduler.json" and v.documents["scheduler.json"]["schema"] == schemas.SCHEDULER
    assert sched["summary"]["initial_action"] == "fast" and sched["summary"]["reachable_states"] == 3
    assert v.report["policy_map"] is None and v.model_files == {}  # only scenarios get a map and a model
    assert list(tmp_path.iterdir()) == [pmdp]  # computing wrote nothing
    out = tmp_path / "out"
    out.mkdir()
    assert v.write_files(out) == [out / "scheduler.json", out / "explanation.json"]
    assert json.loads((out / "scheduler.json").read_text()) == v.documents["scheduler.json"]
    assert v.report_in(out)["scheduler"]["path"] == str(out / "scheduler.json")
    assert v.report["scheduler"]["path"] == "scheduler.json"  # the stored report is left as it was


def test_without_a_value_for_the_parameter(pmdp, tmp_path):
    with pytest.raises(UsageError, match="has no priors .* so parameter p needs a value"):
        _run(pmdp, tmp_path, threshold=0.5)
    with pytest.raises(UsageError, match="q is not a parameter"):
        _run(pmdp, tmp_path, fixed={"p": 0.3, "q": 0.1}, threshold=0.5)


def test_from_state_changes_the_initial_valuation_and_the_values(pmdp, tmp_path):
    base = _run(pmdp, tmp_path, fixed={"p": 0.3}, threshold=0.85)
    moved = _run(pmdp, tmp_path, fixed={"p": 0.3}, threshold=0.85, state={"s": 1})
    assert base["from_state"] is None and moved["from_state"] == {"s": 1}
    assert moved["scheduler"]["summary"]["initial_valuation"] == {"s": 1}
    assert moved["scheduler"]["summary"]["initial_action"] == "safe"
    res = moved["results"]
    assert res["max_safety"]["value"] == pytest.approx(0.9) and res["scheduler_safety"]["value"] == pytest.approx(0.9)
    assert base["results"]["scheduler_safety"]["value"] == pytest.approx(0.7)
    assert (base["verdict"], moved["verdict"]) == ("violated", "holds")
    assert moved["verdict"] == verdict_of(res["scheduler_safety"], 0.85)


def test_from_state_needs_a_state_of_the_model(pmdp, tmp_path):
    with pytest.raises(UsageError, match="--from-state: t is not a variable"):
        _run(pmdp, tmp_path, fixed={"p": 0.3}, threshold=0.5, state={"t": 1})


def test_from_state_with_a_boundary_value_uses_the_model_built_at_it(pmdp, tmp_path):
    # the model is built at the values themselves: p = 0 removes transitions, and the states are
    # those of that model (no parametric numbering to keep)
    r = _run(pmdp, tmp_path, fixed={"p": 0.0}, threshold=0.5, state={"s": 1})
    assert r["from_state"]["s"] == 1


def test_an_unknown_mode_is_a_usage_error(pmdp, tmp_path):
    with pytest.raises(UsageError, match="unknown mode 'cheapest'") as e:
        _run(pmdp, tmp_path, fixed={"p": 0.3}, threshold=0.5, mode="cheapest")
    assert "penalty or constrained" in e.value.hint


@pytest.mark.parametrize("threshold", [-0.1, 1.5])
def test_a_threshold_outside_zero_one_is_a_usage_error(pmdp, tmp_path, threshold):
    with pytest.raises(UsageError, match="--threshold must be a probability"):
        _run(pmdp, tmp_path, fixed={"p": 0.3}, threshold=threshold)


def test_the_default_threshold_applies_without_one(pmdp, tmp_path):
    from twinguard.verifier.core.options import DEFAULT_THRESHOLD

    r = _run(pmdp, tmp_path, fixed={"p": 0.3})
    assert r["threshold"] == DEFAULT_THRESHOLD and r["verdict"] == "violated"


def test_properties_get_their_own_verdicts(pmdp, tmp_path):
    props = ('Pmax=? [F "goal"]', 'P>=0.75 [!"crash" U "goal"]', 'Pmax>=0.8 [!"crash" U "goal"]')
    r = _run(pmdp, tmp_path, fixed={"p": 0.3}, threshold=0.5, properties=props)
    by = {p["property"]: p for p in r["properties"]}
    assert list(by) == list(props)
    assert by[props[0]]["verdict"] is None and by[props[0]]["value"] == pytest.approx(0.81)
    assert by[props[1]]["checked"].startswith("Pmin=? [") and by[props[1]]["value"] == pytest.approx(0.7)
    assert by[props[1]]["verdict"] == "violated" and by[props[1]]["comparison"] == ">="
    assert by[props[2]]["verdict"] == "holds"
    # the safety verdict holds (0.7 >= 0.5) and the headline says so; a violated property makes the
    # exit verdict violated and has its own line
    assert r["safety_verdict"] == "holds" and r["verdict_line"].startswith("Verdict: HOLDS")
    assert props[1] not in r["verdict_line"]
    assert r["verdict"] == r["properties_verdict"] == "violated" and props[1] in r["properties_line"]


def test_a_file_with_only_properties_is_computed(tmp_path):
    path = tmp_path / "plain.prism"
    path.write_text(
        "mdp\nmodule m\n  s : [0..1] init 0;\n  [go] s=0 -> 0.25:(s'=1) + 0.75:(s'=0);\n"
        "  [stop] s=1 -> true;\nendmodule\n"
    )
    r = _run(path, tmp_path, properties=("Pmax=? [F s=1]",))
    assert r["results"] is None and r["scheduler"] is None and r["certificate"] is None
    assert r["verdict"] == "computed" and EXIT_CODES["computed"] == 0
    assert r["properties"][0]["value"] == pytest.approx(1.0)
    with pytest.raises(UsageError, match='has no "goal"/"crash" labels'):
        _run(path, tmp_path)


def test_labels_named_by_the_user_must_exist(pmdp, tmp_path):
    from twinguard.verifier.planning import Spec

    with pytest.raises(ModelError, match='no label "home"'):
        _run(pmdp, tmp_path, fixed={"p": 0.3}, threshold=0.5, spec=Spec(goal="home"), spec_given=True)


def test_progress_is_told_each_stage(pmdp, tmp_path):
    stages = []
    _run(pmdp, tmp_path, fixed={"p": 0.3}, threshold=0.5, progress=stages.append)
    assert stages[0].startswith("parsing ") and any(s.startswith("building ") for s in stages)
    assert any(s.startswith("checking safety and cost") for s in stages)


def test_a_bound_equal_to_the_exact_value(tmp_path):
    path = tmp_path / "coin.prism"
    path.write_text(COIN)
    r = _run(path, tmp_path, threshold=0.5, properties=('P>0.9 [F "goal"]', 'P<=0.9 [F "goal"]'))
    strict, weak = r["properties"]
    # the bound is the written 0.9; the value is exactly 0.9, and its bounds, widened by the
    # rounding error, straddle it: neither verdict may be decided inside rounding noise
    assert strict["bound"] == weak["bound"] == 0.9
    assert strict["lower"] < 0.9 < strict["upper"] and strict["upper"] - strict["lower"] < 1e-12
    assert strict["verdict"] == weak["verdict"] == "inconclusive"


def test_a_property_with_an_unknown_label_is_an_input_error(pmdp, tmp_path):
    with pytest.raises(UsageError) as e:
        _run(pmdp, tmp_path, fixed={"p": 0.3}, threshold=0.5, properties=('Pmax=? [F "nowhere"]',))
    assert e.value.exit_code == 2


def test_a_tiny_scenario(tmp_path):
    s = parse_scenario(
        scenario_toml(width=2, height=2, targets=((1, 1),), failure_level=2, threshold=0.5, estimator="mean"),
        str(tmp_path / "tiny.toml"),
    )
    v = verify_scenario(s, VerifyOptions())
    r = v.report
    assert r["schema"] == schemas.REPORT and r["model"]["name"] == "tiny"
    assert r["estimates"]["q_gen"]["value"] == pytest.approx(2 / 22) and r["estimates"]["q_agg"]["estimator"] == "mean"
    assert r["threshold"] == 0.5
    assert r["verdict"] == verdict_of(r["results"]["scheduler_safety"], 0.5)
    assert r["policy_map"] == "policy_map.json" and "policy_map.json" in v.documents
    assert set(v.model_files) == {"tiny.prism", "tiny.props"} and r["model"]["prism"] == "tiny.prism"
    assert r["certificate"]["ok"]
    assert set(r["scenario"]["actions"]) == set(s.actions())
