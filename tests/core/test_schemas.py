"""The shipped JSON Schemas (verifier/core/jsonschema, twinguard.verifier.core.validate) against real outputs:
every file the real CLI writes -- verify in both modes, a monitor mission and its log, a paused
stream, a sensed mission, predict, sensors, inspect --json, a campaign of two missions, a sweep -- follows
its schema, and a broken copy of each is refused at the JSON path of the problem."""

from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path

import pytest
from click.testing import CliRunner
from jsonschema import Draft202012Validator

from tests.support import write_scenario
from twinguard.verifier.cli import main
from twinguard.verifier.core import options, schemas
from twinguard.verifier.core.bounds import VERDICTS
from twinguard.verifier.core.errors import TwinguardError
from twinguard.verifier.core.validate import DRAFT, file_name, schema_for, shipped, validate, validate_file
from twinguard.verifier.planning.verify import EXIT_CODES

ROOT = Path(__file__).resolve().parents[2]
FOLDER = ROOT / "verifier" / "core" / "jsonschema"

# every document id twinguard writes (mission-log/1 is read, never written)
WRITTEN = {
    schemas.REPORT,
    schemas.SCHEDULER,
    schemas.POLICY_MAP,
    schemas.MISSION_LOG,
    schemas.PREDICTION,
    schemas.MODEL_PREDICTION,
    schemas.SENSORS,
    schemas.CAMPAIGN,
    schemas.CAMPAIGN_TIMINGS,
    schemas.SWEEP,
    schemas.INSPECT,
    schemas.MISSION_SUMMARY,
    schemas.EVALUATION,
    schemas.EXPLANATION,
}

# a 4x4 mission whose damage shows within a few steps (tests/monitor's), and its strain-sensed twin
MISSION = dict(
    name="mission",
    width=4,
    height=4,
    targets=((3, 3),),
    no_fly=((1, 1),),
    initial=(0, 0),
    failure_level=3,
    prior_gen=(2, 20),
    prior_agg=(2, 8),
    threshold=0.5,
    true_gen=0.15,
    true_agg=0.35,
    failure_cost=200,
)
SENSED = dict(MISSION, name="sensed", extra='[monitor]\nsensing = "strain"\n[sensors]\nn_realisations = 30\n')


def run(*args) -> str:
    """The real CLI in this process; its stdout."""
    r = CliRunner().invoke(main, [str(a) for a in args])
    assert r.exit_code in (0, 1, 5, 6), r.output
    assert "error:" not in r.output, r.output
    return r.stdout


@pytest.fixture(scope="module", autouse=True)
def cache(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("TWINGUARD_CACHE", str(tmp_path_factory.mktemp("cache")))
    yield
    mp.undo()


@pytest.fixture(scope="module")
def scenarios(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scenarios")
    return write_scenario(folder, **MISSION), write_scenario(folder, **SENSED)


@pytest.fixture(scope="module")
def verified(scenarios, tmp_path_factory):
    """verify in penalty mode, in constrained mode where the optimum randomises (p = 0.8), and in
    constrained mode where no scheduler meets p (0.95)."""
    root = tmp_path_factory.mktemp("verify")
    mission, _ = scenarios
    run("verify", mission, "--out", root / "penalty", "--no-html")
    run("verify", mission, "--mode", "constrained", "--threshold", "0.8", "--out", root / "constrained", "--no-html")
    run("verify", mission, "--mode", "constrained", "--threshold", "0.95", "--out", root / "infeasible", "--no-html")
    return root


@pytest.fixture(scope="module")
def flown(scenarios, tmp_path_factory):
    """A monitor mission (penalty, with an alert and a crash) with --json, the same mission paused
    by a one-line observation stream, and a strain-sensed mission."""
    root = tmp_path_factory.mktemp("monitor")
    mission, sensed = scenarios
    out = {
        "summary": json.loads(
            run("monitor", mission, "--seed", 3, "--log", root / "m" / "mission.jsonl", "--json", "--no-html")
        )
    }
    first = json.loads((root / "m" / "mission.jsonl").read_text().splitlines()[2])["observation"]
    stream = root / "stream.jsonl"
    stream.write_text(json.dumps({"action": first["action"], "next": first["to"]}) + "\n")
    out["pending"] = json.loads(
        run(
            "monitor",
            mission,
            "--observations",
            stream,
            "--log",
            root / "paused" / "mission.jsonl",
            "--json",
            "--no-html",
        )
    )
    run("monitor", sensed, "--seed", 2, "--log", root / "sensed" / "mission.jsonl", "--no-html")
    return root, out


@pytest.fixture(scope="module")
def twin(scenarios, tmp_path_factory):
    root = tmp_path_factory.mktemp("twin")
    mission, sensed = scenarios
    run("predict", mission, "--horizon", 4, "--times", "0,2,4", "--out", root / "predict")
    printed = json.loads(run("sensors", sensed, "--json", "--out", root / "sensors"))
    return root, printed


@pytest.fixture(scope="module")
def inspected(verified):
    return json.loads(run("inspect", verified / "penalty" / "mission.prism", "--json"))


@pytest.fixture(scope="module")
def campaign(scenarios, tmp_path_factory):
    """Two missions in constrained mode at p = 0.8 (randomised decisions)."""
    out = tmp_path_factory.mktemp("campaign") / "c"
    run(
        "campaign",
        scenarios[0],
        "--runs",
        2,
        "--workers",
        0,
        "--mode",
        "constrained",
        "--threshold",
        "0.8",
        "--out",
        out,
        "--no-html",
    )
    return out


def load(path: Path) -> dict:
    return json.loads(Path(path).read_text())


def with_id(doc: dict, schema_id: str) -> dict:
    """A document whose producer writes no id yet, with the id it will carry (the rest is checked)."""
    return {"schema": schema_id, **doc}


def refused(doc, schema_id=None) -> TwinguardError:
    with pytest.raises(TwinguardError) as e:
        validate(doc, schema_id)
    assert e.value.exit_code == 2 and "does not follow" in e.value.message
    return e.value


# ---------------------------------------------------------------------------------------------
# the schemas themselves


def test_every_written_document_has_a_draft_2020_12_schema_named_after_its_id():
    assert set(shipped()) == WRITTEN
    assert sorted(p.name for p in FOLDER.glob("*.json")) == sorted(file_name(i) for i in WRITTEN)
    for schema_id in WRITTEN:
        s = schema_for(schema_id)
        Draft202012Validator.check_schema(s)
        assert s["$schema"] == DRAFT and s["$id"] == schema_id
        assert (FOLDER / file_name(schema_id)).is_file()
        if schema_id != schemas.MISSION_LOG:  # the log's id is in its header record
            assert s["properties"]["schema"] == {"const": schema_id} and "schema" in s["required"]


def test_the_package_data_ships_every_schema_file():
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    globs = data["package-data"]["twinguard.verifier.core"]
    shipped_files = {p for g in globs for p in (ROOT / "verifier" / "core").glob(g)}
    assert shipped_files == set(FOLDER.glob("*.json")) and shipped_files


def test_enums_are_the_values_the_code_uses():
    report, log = schema_for(schemas.REPORT), schema_for(schemas.MISSION_LOG)
    assert set(report["properties"]["verdict"]["enum"]) == set(EXIT_CODES)
    assert report["$defs"]["constrained"]["properties"]["verdict"]["enum"] == list(VERDICTS)
    assert report["properties"]["mode"]["enum"] == list(options.MODES)
    assert report["$defs"]["estimate"]["properties"]["estimator"]["enum"] == list(options.ESTIMATORS)
    settings = log["$defs"]["settings"]["properties"]
    assert settings["estimator"]["enum"] == list(options.RISK_MEASURES) + [options.ROBUST]
    assert settings["sensing"]["enum"] == list(options.SENSING)
    assert settings["planner"]["enum"] == list(options.PLANNERS)
    assert settings["mode"]["enum"] == list(options.MODES)
    assert log["$defs"]["plan"]["properties"]["verdict"]["enum"] == list(VERDICTS)
    assert schema_for(schemas.PREDICTION)["properties"]["engine"]["enum"] == list(options.ENGINES)


def test_a_definition_shared_by_several_schemas_is_the_same_in_each():
    """Each file stands alone (any validator can use it), so shared pieces are copied: the copies
    must not drift apart."""
    seen: dict[str, tuple[str, dict]] = {}
    shared = 0
    for schema_id in WRITTEN:
        for name, d in schema_for(schema_id).get("$defs", {}).items():
            if name in seen:
                shared += 1
                assert d == seen[name][1], f"$defs/{name} differs between {seen[name][0]} and {schema_id}"
            else:
                seen[name] = (schema_id, d)
    assert shared >= 10


def test_validate_names_the_problem():
    with pytest.raises(TwinguardError, match="no \"schema\" field"):
        validate({"kind": "step"})
    with pytest.raises(TwinguardError, match="no JSON Schema for the id 'twinguard.nonsense/1'"):
        validate({"schema": "twinguard.nonsense/1"})
    e = refused({"schema": schemas.SCHEDULER})
    assert e.field == "$" and "'objective' is a required property" in e.message


def test_validate_file_names_the_file_and_line(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{\"schema\": ")
    with pytest.raises(TwinguardError) as e:
        validate_file(bad)
    assert e.value.file == str(bad) and "not JSON" in e.value.message
    empty = tmp_path / "empty.jsonl"
    empty.write_text("")
    with pytest.raises(TwinguardError, match="holds no record"):
        validate_file(empty)


# ---------------------------------------------------------------------------------------------
# verify


def test_verify_outputs_follow_their_schemas(verified):
    files = {p.relative_to(verified).as_posix(): validate_file(p) for p in sorted(verified.glob("*/*.json"))}
    expected = {
        "penalty/report.json": schemas.REPORT,
        "penalty/scheduler.json": schemas.SCHEDULER,
        "penalty/policy_map.json": schemas.POLICY_MAP,
        "constrained/report.json": schemas.REPORT,
        "constrained/policy_map.json": schemas.POLICY_MAP,
        "constrained/scheduler_min_cost.json": schemas.SCHEDULER,
        "constrained/scheduler_constrained.json": schemas.SCHEDULER,
        "constrained/scheduler_constrained_deterministic.json": schemas.SCHEDULER,
        "constrained/scheduler_max_safety.json": schemas.SCHEDULER,
        "infeasible/report.json": schemas.REPORT,
        "infeasible/policy_map.json": schemas.POLICY_MAP,
        "infeasible/scheduler_min_cost.json": schemas.SCHEDULER,
        "infeasible/scheduler_max_safety.json": schemas.SCHEDULER,
        "penalty/explanation.json": schemas.EXPLANATION,
        "constrained/explanation.json": schemas.EXPLANATION,
        "infeasible/explanation.json": schemas.EXPLANATION,
    }
    assert {k: v for k, v in files.items() if k in expected} == expected
    # the documents exercise what the schemas describe: a randomised scheduler, an infeasible question
    assert load(verified / "constrained" / "scheduler_constrained.json")["kind"] == "memoryless randomised"
    assert load(verified / "infeasible" / "report.json")["constrained"]["optimal"] is None
    assert load(verified / "constrained" / "policy_map.json")["mixed"]  # the map of the randomised optimum


@pytest.mark.parametrize(
    "mutate, path, words",
    [
        (lambda d: d.pop("verdict"), "$", "'verdict' is a required property"),
        (lambda d: d.update(verdict="maybe"), "$.verdict", "is not one of"),
        (lambda d: d.update(threshold="high"), "$.threshold", "is not of type 'number'"),
        (lambda d: d["results"]["max_safety"].update(lower=1.5), "$.results.max_safety.lower", "maximum of 1"),
        (lambda d: d["estimates"]["q_gen"].update(estimator="guess"), "$.estimates.q_gen.estimator", "is not one of"),
        (lambda d: d["certificate"]["checks"][0].pop("ok"), "$.certificate.checks[0]", "'ok' is a required"),
        (
            lambda d: d.update(constrained={"verdict": "holds"}),
            "$.constrained",
            "is not of type 'null'",
        ),  # penalty mode
    ],
)
def test_a_broken_penalty_report_is_refused(verified, mutate, path, words):
    doc = load(verified / "penalty" / "report.json")
    validate(doc)
    mutate(doc)
    e = refused(doc)
    assert e.field == path and words in e.message


@pytest.mark.parametrize(
    "mutate, path",
    [
        (lambda d: d.update(constrained=None), "$.constrained"),  # constrained mode needs it
        (lambda d: d["constrained"]["optimal"].update(safety=-0.1), "$.constrained.optimal.safety"),
        (
            lambda d: d["constrained"]["optimal"]["scheduler"].update(kind="clever"),
            "$.constrained.optimal.scheduler.kind",
        ),
        (lambda d: d["constrained"]["pareto"][0].pop("cost"), "$.constrained.pareto[0]"),
        (lambda d: d["constrained"]["lp"].update(solved="yes"), "$.constrained.lp.solved"),
    ],
)
def test_a_broken_constrained_report_is_refused(verified, mutate, path):
    doc = load(verified / "constrained" / "report.json")
    mutate(doc)
    assert refused(doc).field == path


def test_broken_schedulers_and_policy_maps_are_refused(verified):
    sched = load(verified / "constrained" / "scheduler_constrained.json")
    row = next(i for i, r in enumerate(sched["states"]) if isinstance(r[-1], dict) and len(r[-1]) > 1)
    action = next(iter(sched["states"][row][-1]))
    sched["states"][row][-1][action] = 1.25
    n = len(sched["states"][row]) - 1
    assert refused(sched).field == f"$.states[{row}][{n}].{action}"
    sched = load(verified / "penalty" / "scheduler.json")
    sched["kind"] = "memoryful"
    assert refused(sched).field == "$.kind"
    pmap = load(verified / "penalty" / "policy_map.json")
    pmap["states"][0][-1] = 3.5
    assert refused(pmap).field == "$.states[0][6]"
    pmap = load(verified / "penalty" / "policy_map.json")
    del pmap["initial"]
    assert "'initial' is a required property" in refused(pmap).message
    pmap = load(verified / "constrained" / "policy_map.json")
    pmap["mixed"][0].append("extra")
    assert refused(pmap).field == "$.mixed[0]"


# ---------------------------------------------------------------------------------------------
# monitor: the log, the summary, a paused stream, a sensed mission


def test_mission_logs_follow_the_mission_log_schema(flown):
    root, _ = flown
    for name in ("m", "paused", "sensed"):
        assert validate_file(root / name / "mission.jsonl") == schemas.MISSION_LOG
        for policy in ("policy_t0.json", "policy_final.json"):
            if (root / name / policy).exists():
                assert validate_file(root / name / policy) == schemas.POLICY_MAP
    kinds = {json.loads(x)["kind"] for x in (root / "m" / "mission.jsonl").read_text().splitlines()}
    assert kinds == {"header", "step", "summary"}
    sensed = [json.loads(x) for x in (root / "sensed" / "mission.jsonl").read_text().splitlines()]
    assert any("twin" in r and r["observation"] and "trial_weights" in r["observation"] for r in sensed)


@pytest.mark.parametrize(
    "line, mutate, path",
    [
        (1, lambda r: r.update(prev="1" * 64), "$.prev"),  # the header's is 64 zeros
        (1, lambda r: r["settings"].update(mode="reckless"), "$.settings.mode"),
        (2, lambda r: r.pop("posteriors"), "$"),
        (2, lambda r: r["plan"]["safety"].update(upper=1.01), "$.plan.safety.upper"),
        (2, lambda r: r["plan"].update(route="scenic"), "$.plan.route"),
        (3, lambda r: r["observation"].update(trials=[2]), "$.observation.trials[0]"),
        (3, lambda r: r.update(hash="cafe"), "$.hash"),
        (-1, lambda r: r.update(outcome="landed"), "$.outcome"),
        (-1, lambda r: r["posteriors"]["q_gen"].update(mean=7), "$.posteriors.q_gen.mean"),
    ],
)
def test_a_broken_log_record_is_refused_at_its_line(flown, tmp_path, line, mutate, path):
    root, _ = flown
    lines = (root / "m" / "mission.jsonl").read_text().splitlines()
    n = line if line > 0 else len(lines)
    rec = json.loads(lines[n - 1])
    mutate(rec)
    lines[n - 1] = json.dumps(rec)
    broken = tmp_path / "mission.jsonl"
    broken.write_text("\n".join(lines) + "\n")
    with pytest.raises(TwinguardError) as e:
        validate_file(broken)
    assert (e.value.file, e.value.line, e.value.field) == (str(broken), n, path)


def test_a_flying_step_needs_its_plan_and_a_finished_one_has_none(flown):
    root, _ = flown
    steps = [json.loads(x) for x in (root / "m" / "mission.jsonl").read_text().splitlines()][1:-1]
    flying = next(r for r in steps if r["status"] == "flying")
    assert refused(dict(flying, plan=None), schemas.MISSION_LOG).field == "$.plan"
    last = steps[-1]
    assert last["status"] != "flying"
    assert (
        refused(dict(last, decision={"action": "x", "policy": "min_cost"}), schemas.MISSION_LOG).field == "$.decision"
    )


def test_the_monitor_summary_and_a_pause_follow_the_summary_schema(flown):
    _, out = flown
    summary, pending = out["summary"], out["pending"]
    assert summary["kind"] == "summary" and pending["kind"] == "pending"
    assert validate(summary) == validate(pending) == schemas.MISSION_SUMMARY
    assert refused(dict(summary, alerts=-1)).field == "$.alerts"
    assert refused(dict(summary, initial_cost_split={"expected_failure_cost": 1.0})).field == "$.initial_cost_split"
    assert refused({k: v for k, v in pending.items() if k != "log"}).field == "$"


# ---------------------------------------------------------------------------------------------
# the twin: predict, sensors


def test_prediction_follows_its_schema(twin):
    root, _ = twin
    path = root / "predict" / "prediction.json"
    assert validate_file(path) == schemas.PREDICTION
    doc = load(path)
    doc["marginals"][1][0] = 1.5
    assert refused(doc).field == "$.marginals[1][0]"
    doc = load(path)
    doc["selected"]["later"] = doc["selected"]["0"]
    assert refused(doc).field == "$.selected"
    doc = load(path)
    doc["belief"][0].append(1)
    assert refused(doc).field == "$.belief[0]"


def test_sensors_files_follow_their_schema(twin, flown):
    root, printed = twin
    written = load(root / "sensors" / "sensors.json")
    assert validate(written) == validate(printed) == schemas.SENSORS
    mission = with_id(load(flown[0] / "sensed" / "sensors.json"), schemas.SENSORS)
    assert validate(mission) == schemas.SENSORS
    assert refused(dict(written, accuracy=1.2)).field == "$.accuracy"
    assert refused(dict(mission, counts=[[1, -1, 0, 0]] * 16)).field == "$.counts[0][1]"
    assert refused(dict(printed, source="guessed")).field == "$.source"


def test_the_sensors_document_carries_its_id_and_keeps_the_cache_key(scenarios, tmp_path):
    """sensors_document is the one builder of sensors.json; the id stays out of SensorModel.as_dict,
    which keys the confusion cache, so matrices cached before keep being found."""
    from twinguard.generator import load_scenario
    from twinguard.verifier.twin.assimilation import sensor_model_for
    from twinguard.verifier.twin.confusion import confusion_matrix
    from twinguard.verifier.twin.sensors import SensorModel, sensors_document

    model = sensor_model_for(load_scenario(scenarios[1]))
    conf = confusion_matrix(model, tmp_path)
    doc = sensors_document(model, conf.as_dict(), scenario="sensed", source=conf.source)
    assert validate(doc) == schemas.SENSORS and doc["sensor_key"] == doc["key"] == model.key()
    assert "schema" not in model.as_dict()
    assert SensorModel().key() == "71044339cc307335"  # the key of every cache written so far
    assert confusion_matrix(model, tmp_path).source == "cache"


def test_a_sensed_missions_sensors_file_carries_its_id(flown):
    assert load(flown[0] / "sensed" / "sensors.json").get("schema") == schemas.SENSORS


# ---------------------------------------------------------------------------------------------
# inspect --json


def test_inspect_json_follows_its_schema(inspected):
    assert validate(inspected) == schemas.INSPECT
    assert inspected["size"]["states"] > 0
    broken = copy.deepcopy(inspected)
    broken["modules"][0]["variables"][0]["type"] = "float"
    assert refused(broken).field == "$.modules[0].variables[0].type"
    broken = copy.deepcopy(inspected)
    del broken["labels"]
    assert refused(broken).field == "$"


# ---------------------------------------------------------------------------------------------
# campaigns and sweeps


def test_a_campaign_follows_its_schema(campaign):
    assert validate_file(campaign / "campaign.json") == schemas.CAMPAIGN
    logs = sorted(campaign.glob("mission-seed*.jsonl"))
    assert len(logs) == 2 and all(validate_file(p) == schemas.MISSION_LOG for p in logs)
    records = [json.loads(x) for p in logs for x in p.read_text().splitlines()]
    assert any(r.get("plan") and r["plan"]["route"] == "storm" and "constrained_cost" in r["plan"] for r in records)
    doc = load(campaign / "campaign.json")
    doc["crash_rate"]["rate"] = 2
    assert refused(doc).field == "$.crash_rate.rate"
    doc = load(campaign / "campaign.json")
    del doc["missions"][1]["outcome"]
    assert refused(doc).field == "$.missions[1]"
    doc = load(campaign / "campaign.json")
    doc["actual_cost"]["ci95"] = [1.0]
    assert refused(doc).field == "$.actual_cost.ci95"


def test_a_campaign_s_timings_follow_their_schema(campaign):
    assert validate_file(campaign / "timings.json") == schemas.CAMPAIGN_TIMINGS
    doc = load(campaign / "timings.json")
    assert doc["last_run"]["finished"] is True and len(doc["missions"]) == 2
    doc["missions"]["0"]["steps"] = 0
    assert refused(doc).field == "$.missions['0'].steps"
    doc = load(campaign / "timings.json")
    doc["missions"]["x"] = doc["missions"]["0"]
    assert refused(doc).field == "$.missions"


def _sweep_of(campaign_doc: dict) -> dict:
    """A sweep document around a real campaign's statistics (the shape `twinguard sweep` writes)."""
    stats = {k: v for k, v in campaign_doc.items() if k not in ("kind", "schema", "missions")}
    return {
        "schema": schemas.SWEEP,
        "kind": "sweep",
        "scenario": campaign_doc["scenario"],
        "runs": campaign_doc["runs"],
        "seeds": campaign_doc["seeds"],
        "axes": [{"field": "failure.cost", "values": [200, 1000]}],
        "configurations": [
            {
                "values": {"failure.cost": c},
                "folder": f"failure.cost={c}",
                "scenario": f"configs/failure.cost={c}.toml",
                "exit_code": 0,
                "statistics": copy.deepcopy(stats),
            }
            for c in (200, 1000)
        ],
    }


def test_the_sweep_schema_takes_campaign_statistics_per_configuration(campaign):
    doc = _sweep_of(load(campaign / "campaign.json"))
    assert validate(doc) == schemas.SWEEP
    broken = copy.deepcopy(doc)
    del broken["configurations"][1]["statistics"]["goal_rate"]
    assert refused(broken).field == "$.configurations[1].statistics"
    broken = copy.deepcopy(doc)
    broken["configurations"] = []
    assert refused(broken).field == "$.configurations"
    broken = copy.deepcopy(doc)
    broken["axes"][0]["values"] = []
    assert refused(broken).field == "$.axes[0].values"
    broken = copy.deepcopy(doc)
    broken["configurations"][0]["exit_code"] = 3
    assert refused(broken).field == "$.configurations[0].exit_code"


def test_a_real_sweep_follows_its_schema(scenarios, tmp_path):
    out = tmp_path / "sweep"
    # --no-html: the sweep's report and figures are tests/campaign/test_sweep.py's
    run("sweep", scenarios[0], "--set", "failure.cost=200,1000", "--runs", 1, "--workers", 0, "--out", out, "--no-html")
    assert validate_file(out / "sweep.json") == schemas.SWEEP
    doc = load(out / "sweep.json")
    assert [c["values"] for c in doc["configurations"]] == [{"failure.cost": 200}, {"failure.cost": 1000}]
