"""twinguard.verify: a typed result with the numbers of ``twinguard verify --json``, computed
without a folder; ``write()`` writes the files ``twinguard verify -o`` writes."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from click.testing import CliRunner

import twinguard
from twinguard.verifier.cli import main
from twinguard.verifier.core.bounds import Bounds
from twinguard.verifier.core.errors import ModelError, UsageError

VOLATILE = ("created", "timings", "versions", "seconds")  # wall-clock fields


def _cli_json(*args: str) -> dict:
    r = CliRunner().invoke(main, ["verify", "--json", "--no-html", *args])
    assert r.exit_code in (0, 1, 3), r.output
    return json.loads(r.stdout)


def _without(obj, keys=VOLATILE):
    if isinstance(obj, dict):
        return {k: _without(v, keys) for k, v in obj.items() if k not in keys}
    if isinstance(obj, list):
        return [_without(v, keys) for v in obj]
    return obj


def _files(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def default(tmp_path_factory):
    """The bundled default scenario, verified by the API in an empty working folder."""
    cwd = tmp_path_factory.mktemp("cwd")
    before = os.getcwd()
    os.chdir(cwd)
    try:
        result = twinguard.verify("uav_delivery")
    finally:
        os.chdir(before)
    assert list(cwd.iterdir()) == []  # computing wrote nothing, not even reports/out
    return result


def test_the_typed_result_has_the_numbers_of_the_json_report(default, tmp_path):
    out = tmp_path / "cli"
    report = _cli_json("--out", str(out))
    res = report["results"]
    for name in ("max_safety", "min_cost", "scheduler_safety", "scheduler_cost"):
        assert getattr(default, name) == Bounds.of_dict(res[name]), name
    assert (default.verdict, default.safety_verdict, default.verdict_line) == (
        report["verdict"],
        report["safety_verdict"],
        report["verdict_line"],
    )
    assert default.threshold == report["threshold"] == 0.9 and default.exit_code == 0
    m = report["model"]
    assert (default.model.states, default.model.transitions, default.model.choices) == (
        m["states"],
        m["transitions"],
        m["choices"],
    )
    assert default.parameters == tuple(m["parameters"])
    for k, e in report["estimates"].items():
        est = default.estimates[k]
        assert (est.value, est.estimator, est.level) == (e["value"], e["estimator"], e["level"])
        assert est.posterior == (e["posterior"]["alpha"], e["posterior"]["beta"])
    assert default.certificate_ok is report["certificate"]["ok"] is True
    assert default.certificate == report["certificate"]
    assert default.scheduler == "scheduler.json" and set(default.schedulers) == {"scheduler.json"}
    assert default.policy_map is not None and default.policy_map.name == "policy_map.json"
    doc = json.loads((out / "scheduler.json").read_text())
    assert dict(default.schedulers["scheduler.json"].document) == doc and default.schedulers["scheduler.json"].kind
    # the whole report: to_json(folder) is what --json -o folder prints, wall-clock fields aside
    assert _without(default.to_json(out)) == _without(report)
    assert default.to_json()["scheduler"]["path"] == "scheduler.json"  # without a folder: bare names


def test_write_writes_the_files_of_the_command(default, tmp_path):
    cli, api = tmp_path / "cli", tmp_path / "api"
    r = CliRunner().invoke(main, ["verify", "--out", str(cli)])
    assert r.exit_code == 0, r.output
    paths = default.write(api)
    assert paths == (api / "report.json", api / "report.md", api / "report.html")
    assert _files(api) == _files(cli) and {"uav_delivery.prism", "policy_map.json", ".twinguard"} < _files(api)
    clocked = {"report.json", "report.md", "report.html", "explanation.json"}
    for name in _files(cli) - clocked:  # no wall-clock field in these
        assert (api / name).read_bytes() == (cli / name).read_bytes(), name
    e_api, e_cli = (json.loads((d / "explanation.json").read_text()) for d in (api, cli))
    assert {**e_api, "timings": None} == {**e_cli, "timings": None}
    assert dict(default.explanation or {}) == e_api  # the result holds the explanation it writes
    a, c = (json.loads((d / "report.json").read_text().replace(str(d), "OUT")) for d in (api, cli))
    assert _without(a) == _without(c)
    assert a["scheduler"]["path"] == "OUT/scheduler.json" and a["model"]["prism"] == "OUT/uav_delivery.prism"
    with pytest.raises(UsageError, match="not empty and was not written by `twinguard verify`"):
        (tmp_path / "other").mkdir()
        (tmp_path / "other" / "mine.txt").write_text("x")
        default.write(tmp_path / "other")


def test_constrained_mode_reports_the_constrained_plan(tiny, tmp_path):
    result = twinguard.verify(tiny, mode="constrained", threshold=0.9)
    report = _cli_json(str(tiny), "--mode", "constrained", "--threshold", "0.9", "--out", str(tmp_path / "c"))
    c = report["constrained"]
    plan = c["optimal"] if c["feasible"] else c["safest"]
    assert result.scheduler_safety == Bounds.of_dict(plan["storm"]["safety"])
    assert result.scheduler_cost == Bounds.of_dict(plan["storm"]["cost"])
    assert result.scheduler == Path(report["scheduler"]["path"]).name
    expected = {Path(c[k]["scheduler"]["path"]).name for k in ("optimal", "deterministic", "safest") if c[k]}
    assert expected | {"scheduler_min_cost.json"} == set(result.schedulers)
    assert _without(result.to_json(tmp_path / "c")) == _without(report)


def test_a_prism_file_with_fixed_values_and_a_property(tmp_path):
    prism = tmp_path / "m.prism"
    prism.write_text(
        "mdp\nconst double p;\nmodule m\n  s : [0..2] init 0;\n  [go] s=0 -> (1-p):(s'=1) + p:(s'=2);\n"
        "  [stop] s>0 -> true;\nendmodule\nrewards \"cost\"\n  [go] true : 1;\nendrewards\n"
        'label "goal" = s=1;\nlabel "crash" = s=2;\n'
    )
    result = twinguard.verify(prism, values={"p": 0.25}, threshold=0.7, properties=['Pmax>=0.8 [F "goal"]'])
    assert result.scheduler_safety.lower <= 0.75 <= result.scheduler_safety.upper
    assert result.safety_verdict == "holds" and result.properties[0].verdict == "violated"
    assert result.verdict == "violated" and result.exit_code == 1
    assert result.policy_map is None and result.verification.model_files == {}
    assert result.to_json()["model"]["prism"] == str(prism)


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"estimator": "median"}, "unknown estimator 'median'"),
        ({"values": {"q_gen": 1.5}}, "values q_gen=1.5: a damage probability must lie in"),
        ({"posteriors": {"q_gen": (0, 3)}}, "Beta parameters must be finite and > 0"),
        ({"mode": "cheapest"}, "unknown mode 'cheapest'"),
        ({"constants": {"N": 3}}, "--const is for PRISM files"),
    ],
)
def test_bad_input_is_an_error_naming_it(tiny, kw, message):
    with pytest.raises(UsageError, match=message):
        twinguard.verify(tiny, **kw)


def test_what_cannot_be_verified(tmp_path):
    with pytest.raises(UsageError, match="cannot verify a int"):
        twinguard.verify(42)  # type: ignore[arg-type]
    with pytest.raises(UsageError, match="no such PRISM file"):
        twinguard.verify(tmp_path / "absent.prism")


def test_the_robust_estimator_reports_the_robust_plan_over_the_box(tiny, tmp_path):
    from twinguard.verifier.core.bounds import verdict_of

    result = twinguard.verify(tiny, estimator="robust", credibility=0.9)
    report = _cli_json(str(tiny), "--estimator", "robust", "--credibility", "0.9", "--out", str(tmp_path / "r"))
    assert result.worst_case_safety == Bounds.of_dict(report["results"]["worst_case_safety"])
    assert result.worst_case_cost == Bounds.of_dict(report["results"]["worst_case_cost"])
    assert result.safety_verdict == verdict_of(result.worst_case_safety, result.threshold) == report["safety_verdict"]
    plan = report["robust"]["plan"]
    assert result.scheduler_safety == Bounds.of_dict(plan["safety_at_estimates"])
    assert result.scheduler == "scheduler_robust.json" and "scheduler_robust.json" in result.schedulers
    assert _without(result.to_json(tmp_path / "r")) == _without(report)


def test_a_time_limit_runs_storm_in_a_child_that_a_crash_cannot_take_down(tmp_path):
    """With ``time_limit`` Storm runs in a child process: a file that kills Storm by a signal is a
    ModelError naming the file (in this process it would end the caller), and a file that does not
    gives the numbers of an in-process run."""
    crash = tmp_path / "crash.prism"
    crash.write_text("mdp\nmodule m\n  s : [0..1] init 0;\n  [a] s=0 -> 1/0:(s'=1);\nendmodule\n")
    with pytest.raises(ModelError, match=r"Storm crashed \(SIG") as raised:
        twinguard.verify(crash, time_limit=60)
    assert raised.value.exit_code == 2 and str(crash) in str(raised.value)
    fine = tmp_path / "fine.prism"
    fine.write_text(
        "mdp\nmodule m\n  s : [0..2] init 0;\n  [a] s=0 -> 0.75:(s'=1) + 0.25:(s'=2);\nendmodule\n"
        'label "goal" = s=1;\nlabel "crash" = s=2;\nrewards "cost" [a] true : 3; endrewards\n'
    )
    here, there = twinguard.verify(fine, threshold=0.7), twinguard.verify(fine, threshold=0.7, time_limit=60)
    assert (there.verdict, there.max_safety, there.min_cost) == (here.verdict, here.max_safety, here.min_cost)
    assert there.verdict == "holds" and there.max_safety.lower <= 0.75 <= there.max_safety.upper
    with pytest.raises(UsageError, match="time_limit=0"):
        twinguard.verify(fine, time_limit=0)
