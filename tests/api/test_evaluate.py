"""twinguard.evaluate: a VerifyResult's scheduler (or a run folder's) at a point or over a box, the
numbers of ``twinguard evaluate --json``."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

import twinguard
from twinguard.verifier.cli import main
from twinguard.verifier.core.errors import UsageError


@pytest.fixture(scope="module")
def verified(tiny, tmp_path_factory):
    result = twinguard.verify(tiny)
    folder = tmp_path_factory.mktemp("run") / "run"
    result.write(folder, html=False)
    return result, folder


def _cli(*args: str) -> dict:
    r = CliRunner().invoke(main, ["evaluate", "--json", *args])
    assert r.exit_code in (0, 1, 3), r.output
    return json.loads(r.stdout)


def test_at_the_estimates_it_gives_verify_s_numbers(verified):
    result, folder = verified
    ev = twinguard.evaluate(result, threshold=0.9)
    assert ev.point == {k: e.value for k, e in result.estimates.items()}
    assert ev.safety.lower <= result.scheduler_safety.value <= ev.safety.upper
    assert ev.cost.lower <= result.scheduler_cost.value <= ev.cost.upper
    doc = _cli(str(folder), "--threshold", "0.9")
    assert ev.safety.as_dict() == doc["safety"] and ev.cost.as_dict() == doc["cost"]
    assert ev.verdict == doc["verdict"] and ev.exit_code == {"holds": 0, "violated": 1, "inconclusive": 3}[ev.verdict]
    assert ev.model == "tiny.prism" and ev.scheduler == "scheduler.json"
    assert twinguard.evaluate(folder, threshold=0.9).to_json()["safety"] == doc["safety"]


def test_over_a_box_as_a_mapping_or_as_text(verified):
    result, folder = verified
    box = {"q_gen": (0.05, 0.1), "q_agg": (0.1, 0.2)}
    ev = twinguard.evaluate(result, region=box)
    doc = _cli(str(folder), "--region", "0.05<=q_gen<=0.1,0.1<=q_agg<=0.2")
    assert ev.safety.as_dict() == doc["safety"] and ev.cost.as_dict() == doc["cost"]
    assert ev.region == box and ev.point is None and len(doc["corners"]) == 4
    assert ev.safety.lower <= ev.safety.value <= ev.safety.upper


def test_another_scheduler_of_the_result_and_bad_requests(verified, tiny):
    result, _ = verified
    constrained = twinguard.verify(tiny, mode="constrained")
    ev = twinguard.evaluate(constrained, scheduler="scheduler_max_safety.json")
    assert ev.scheduler == "scheduler_max_safety.json" and ev.document["scheduler"]["picked"] == "the scheduler named"
    with pytest.raises(UsageError, match="the result has no scheduler 'nope.json'"):
        twinguard.evaluate(result, scheduler="nope.json")
    with pytest.raises(UsageError, match="not both"):
        twinguard.evaluate(result, at={"q_gen": 0.1, "q_agg": 0.1}, region={"q_gen": (0.1, 0.2), "q_agg": (0.1, 0.2)})
    with pytest.raises(UsageError, match="a damage probability must lie in"):
        twinguard.evaluate(result, at={"q_gen": 2.0, "q_agg": 0.1})
