"""Issue 24, "lost or misread data": input that was accepted and misread, or output that two runs
could corrupt, now refused with exit 2 naming the file and line (or the option, or the process)."""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from tests.support import write_log, write_scenario
from twinguard.verifier.cli import main
from twinguard.verifier.core.files import LOCK, MARKER, read_marker
from twinguard.verifier.core.locks import hold
from twinguard.verifier.core.missionlog import has_steps, read_log, strip_volatile
from twinguard.verifier.core.options import MAX_LOG_LINE, MAX_OBSERVATION_LINE


def cli(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    return write_scenario(tmp_path_factory.mktemp("scenario"), true_gen=0.1, true_agg=0.2)


@pytest.fixture(scope="module")
def mission(scenario, tmp_path_factory):
    """A finished mission of the tiny scenario (its run folder)."""
    run = tmp_path_factory.mktemp("mission") / "run"
    r = cli("monitor", scenario, "--seed", 1, "-o", run, "--no-html")
    assert r.exit_code in (0, 1, 5), r.output
    return run


@pytest.fixture(scope="module")
def verified(scenario, tmp_path_factory):
    """A verify run of the tiny scenario (its run folder)."""
    run = tmp_path_factory.mktemp("verified") / "run"
    r = cli("verify", scenario, "-o", run, "--no-html")
    assert r.exit_code in (0, 1, 3), r.output
    return run


def copy_of(folder, tmp_path):
    out = tmp_path / folder.name
    shutil.copytree(folder, out)
    return out


# -- item 7: a setting of a .props file given twice -----------------------------------------------


def test_verify_refuses_a_properties_file_that_sets_a_parameter_twice(tmp_path):
    gen = cli("generate", "uav_delivery", "-o", tmp_path)
    assert gen.exit_code == 0, gen.output
    props = tmp_path / "uav_delivery.props"
    lines = props.read_text().splitlines(keepends=True)
    n = next(i for i, line in enumerate(lines) if line.startswith("// twinguard-setting: q_agg"))
    lines.insert(n + 1, "// twinguard-setting: q_agg = 0.9  (given)\n")
    props.write_text("".join(lines))
    r = cli("verify", tmp_path / "uav_delivery.prism", "-o", tmp_path / "run")
    assert r.exit_code == 2, r.output
    assert f"{props}:{n + 2}: q_agg is set twice, on lines {n + 1} and {n + 2}" in r.stderr
    assert not (tmp_path / "run").exists()


# -- item 4: duplicate JSON keys, everywhere JSON is read ----------------------------------------


def test_an_observation_line_naming_a_key_twice_is_refused(scenario, mission, tmp_path):
    """The last "action" won: the update went to the other manoeuvre class's parameter."""
    recs = [json.loads(line) for line in (mission / "mission.jsonl").read_text().splitlines()]
    lines = [
        json.dumps({"action": r["observation"]["action"], "next": r["observation"]["to"]})
        for r in recs
        if r["kind"] == "step" and r["observation"]
    ]
    other = "aggressive_north" if not lines[1].startswith('{"action": "aggressive_north"') else "gentle_north"
    lines[1] = lines[1].replace("{", '{"action": "' + other + '", ', 1)
    obs = tmp_path / "obs.jsonl"
    obs.write_text("".join(line + "\n" for line in lines))
    r = cli("monitor", scenario, "--observations", obs, "-o", tmp_path / "run", "--no-html")
    assert r.exit_code == 2, r.output
    assert f'{obs}:2: ambiguous JSON (the key "action" appears twice in one object, columns 2 and ' in r.stderr
    logged = (tmp_path / "run" / "mission.jsonl").read_text().splitlines()
    assert len(logged) == 3  # the header, t=0 and the first line's step stay in the log


def test_a_log_record_naming_a_key_twice_is_refused_by_report_and_resume(scenario, mission, tmp_path):
    """A forged first "outcome" kept the chain valid (the last one, hashed, won)."""
    run = copy_of(mission, tmp_path)
    log = run / "mission.jsonl"
    lines = log.read_text().splitlines(keepends=True)
    n = len(lines)
    assert json.loads(lines[-1])["kind"] == "summary"
    lines[-1] = lines[-1].replace("{", '{"outcome":"crash",', 1)
    log.write_text("".join(lines))
    want = f'mission.jsonl:{n}: line {n} is ambiguous JSON (the key "outcome" appears twice in one object'
    r = cli("report", run)
    assert r.exit_code == 2 and want in r.stderr, r.output
    r = cli("monitor", scenario, "--log", log, "--resume", "--no-html")
    assert r.exit_code == 2 and want in r.stderr, r.output


def test_a_report_json_naming_a_key_twice_is_refused_with_its_line(verified, tmp_path):
    run = copy_of(verified, tmp_path)
    report = run / "report.json"
    text = report.read_text()
    assert text.count('"schema": ') == 1
    report.write_text(text.replace('"schema": ', '"schema": "x",\n  "schema": ', 1))
    line = report.read_text()[: report.read_text().index('"schema": "x"')].count("\n") + 1
    r = cli("report", run)
    assert r.exit_code == 2, r.output
    assert f'the key "schema" appears twice in one object, lines {line} and {line + 1}' in r.stderr
    assert str(report) in r.stderr


def test_a_scheduler_file_naming_a_key_twice_is_refused(verified, tmp_path):
    run = copy_of(verified, tmp_path)
    sched = run / "scheduler.json"
    doc = sched.read_text()
    sched.write_text(doc.replace("{", '{"variables": [],', 1))
    r = cli("evaluate", sched)
    assert r.exit_code == 2, r.output
    assert f'{sched}: line 1: ambiguous JSON (the key "variables" appears twice' in r.stderr


@pytest.mark.parametrize("name", ["policy_t0.json", "policy_final.json"])
def test_a_policy_map_naming_a_key_twice_is_refused(mission, tmp_path, name):
    run = copy_of(mission, tmp_path)
    path = run / name
    path.write_text(path.read_text().replace("{", '{"objective": "forged",', 1))
    r = cli("report", run)
    assert r.exit_code == 2, r.output
    assert f'{path} is ambiguous JSON (the key "objective" appears twice' in r.stderr


def test_a_marker_naming_its_kind_twice_is_no_marker(tmp_path):
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / MARKER).write_text('{"kind": "verify", "kind": "monitor", "version": "1"}\n')
    assert read_marker(folder) is None
    (folder / "precious.txt").write_text("mine")
    r = cli("verify", "uav_delivery", "-o", folder)
    assert r.exit_code == 2 and "was not written by `twinguard verify`" in r.stderr, r.output


# -- item 5: impossible logs that `report` rendered ---------------------------------------------


def _rehashed(mission, tmp_path, edit):
    """A copy of the mission's folder whose log is edited and hashed again (the chain holds)."""
    run = copy_of(mission, tmp_path)
    log = run / "mission.jsonl"
    recs = [json.loads(line) for line in log.read_text().splitlines()]
    write_log(log, edit(recs))
    return run, log


@pytest.mark.parametrize(
    "edit, where, message",
    [
        (lambda r: r + [r[-1]], lambda n: n + 1, "a summary record after the summary on line {n}"),
        (
            lambda r: r[:-1] + [{**r[-2], "t": r[-2]["t"] + 1}, r[-1]],
            lambda n: n,
            "a step after the mission ended",
        ),
    ],
    ids=["two summaries", "a step after the end"],
)
def test_report_and_resume_refuse_an_impossible_log_alike(scenario, mission, tmp_path, edit, where, message):
    n = len((mission / "mission.jsonl").read_text().splitlines())
    run, log = _rehashed(mission, tmp_path, edit)
    want = f"mission.jsonl:{where(n)}: line {where(n)}: " + message.format(n=n)
    r = cli("report", run)
    assert r.exit_code == 2 and want in r.stderr, r.output
    r = cli("monitor", scenario, "--log", log, "--resume", "--no-html")
    assert r.exit_code == 2 and want in r.stderr, r.output


# -- item 6: a giant line ------------------------------------------------------------------------

ROOT = Path(__file__).resolve().parents[2]
GUARD = 3 << 30  # address space of the child: a reader that grew with the line would stop there


def test_a_giant_observation_line_is_refused_naming_it(scenario, mission, tmp_path):
    recs = [json.loads(line) for line in (mission / "mission.jsonl").read_text().splitlines()]
    first = next(r["observation"] for r in recs if r["kind"] == "step" and r["observation"])
    obs = tmp_path / "obs.jsonl"
    line = json.dumps({"action": first["action"], "next": first["to"]})
    obs.write_bytes(line.encode() + b"\n" + b'{"action": "' + b"x" * (MAX_OBSERVATION_LINE + 10))
    r = cli("monitor", scenario, "--observations", obs, "-o", tmp_path / "run", "--no-html")
    assert r.exit_code == 2, r.output
    assert f"{obs}:2: the line is longer than {MAX_OBSERVATION_LINE:,} bytes" in r.stderr


def _run_guarded(args, cwd):
    """``python -m twinguard ARGS`` with its address space capped; (exit code, stderr, peak RSS in bytes)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    env.pop("TWINGUARD_DEBUG", None)
    proc = subprocess.Popen(
        [sys.executable, "-m", "twinguard", *map(str, args)],
        cwd=cwd,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_AS, (GUARD, GUARD)),
    )
    err = proc.stderr.read().decode()
    proc.stderr.close()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, err, usage.ru_maxrss * 1024


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="no /dev/zero")
def test_dev_zero_as_observations_is_refused_without_reading_it_whole(scenario, tmp_path):
    """It grew memory to twice the line read so far and ended in an internal MemoryError (exit 4)."""
    code, err, peak = _run_guarded(
        ["monitor", scenario, "--observations", "/dev/zero", "-o", tmp_path / "run", "--no-html"], tmp_path
    )
    assert code == 2, err
    assert f"error: /dev/zero:1: the line is longer than {MAX_OBSERVATION_LINE:,} bytes" in err
    assert peak < 1 << 30, f"peak RSS {peak >> 20} MiB"


def test_a_giant_log_line_is_refused_naming_it(mission, tmp_path):
    run = copy_of(mission, tmp_path)
    log = run / "mission.jsonl"
    data = log.read_bytes().split(b"\n")
    data.insert(2, b'{"kind": "step", "pad": "' + b"x" * MAX_LOG_LINE + b'"}')
    log.write_bytes(b"\n".join(data))
    r = cli("report", run)
    assert r.exit_code == 2, r.output
    assert f"mission.jsonl:3: line 3: the line is longer than {MAX_LOG_LINE:,} bytes" in r.stderr


# -- item 3: two writers on one run folder -------------------------------------------------------


def _start(args, cwd, stdin=subprocess.DEVNULL):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    env.pop("TWINGUARD_DEBUG", None)
    return subprocess.Popen(
        [sys.executable, "-m", "twinguard", *map(str, args)],
        cwd=cwd,
        env=env,
        stdin=stdin,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )


def _lines_of(path) -> int:
    try:
        return path.read_bytes().count(b"\n")
    except OSError:
        return 0


def _observations(mission) -> list[bytes]:
    recs = [json.loads(line) for line in (mission / "mission.jsonl").read_text().splitlines()]
    return [
        json.dumps({"action": r["observation"]["action"], "next": r["observation"]["to"]}).encode() + b"\n"
        for r in recs
        if r["kind"] == "step" and r["observation"]
    ]


def test_a_second_writer_is_refused_while_the_first_monitor_flies(scenario, mission, tmp_path):
    """Issue 24's scenario: `monitor --resume` started while the first monitor still ran; both went
    on and the log ended corrupted. The first holds its folder: the second (a resume, or a new
    mission into the same folder) exits 2 naming it, and the first completes a valid log."""
    lines = _observations(mission)
    run = tmp_path / "run"
    log = run / "mission.jsonl"
    first = _start(["monitor", scenario, "--observations", "-", "-o", run, "--no-html"], tmp_path, subprocess.PIPE)
    try:
        first.stdin.write(lines[0])
        first.stdin.flush()
        deadline = time.monotonic() + 120
        while _lines_of(log) < 3 and first.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)  # the header, t=0 and the first step: now it waits for the next line
        assert first.poll() is None and _lines_of(log) == 3, first.stderr.read().decode()
        obs = tmp_path / "obs.jsonl"
        obs.write_bytes(b"".join(lines))
        for second in (
            ["monitor", scenario, "--observations", "-", "--log", log, "--resume", "--no-html"],
            ["monitor", scenario, "--observations", "-", "-o", run, "--no-html"],
            ["monitor", scenario, "--seed", 1, "-o", run, "--no-html"],
        ):
            with open(obs, "rb") as feed:
                other = _start(second, tmp_path, feed)
                out, err = other.communicate(timeout=120)
            assert other.returncode == 2, err.decode()
            assert f"is in use: process {first.pid} (`twinguard monitor " in err.decode(), err.decode()
        assert _lines_of(log) == 3  # nothing was written by the refused runs
        out, err = first.communicate(b"".join(lines[1:]), timeout=120)
    finally:
        if first.poll() is None:
            os.killpg(first.pid, 9)
            first.wait()
    assert first.returncode in (0, 1, 5), err.decode()
    header, steps, summary, _ = read_log(log, repair=False)
    assert summary is not None and len(steps) == len(lines) + 1
    assert [strip_volatile(r) for r in steps] == [strip_volatile(r) for r in read_log(mission / "mission.jsonl")[1]]
    assert not (run / LOCK).exists()
    r = cli("report", run)
    assert r.exit_code == 0, r.output


def test_a_killed_monitor_leaves_no_lock_behind(scenario, mission, tmp_path):
    """The lock dies with its process (and with the engine's helpers, forks that close it): the
    resume right after a kill -9 of the monitor alone is not refused."""
    lines = _observations(mission)
    run = tmp_path / "run"
    log = run / "mission.jsonl"
    first = _start(["monitor", scenario, "--observations", "-", "-o", run, "--no-html"], tmp_path, subprocess.PIPE)
    first.stdin.write(lines[0])
    first.stdin.flush()
    deadline = time.monotonic() + 120
    while _lines_of(log) < 3 and first.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    os.kill(first.pid, 9)  # the monitor alone, not its process group
    first.communicate()
    assert (run / LOCK).exists()  # left behind, with a dead pid in it
    obs = tmp_path / "obs.jsonl"
    obs.write_bytes(b"".join(lines))
    with open(obs, "rb") as feed:
        again = _start(
            ["monitor", scenario, "--observations", "-", "--log", log, "--resume", "--no-html"], tmp_path, feed
        )
        out, err = again.communicate(timeout=120)
    assert again.returncode in (0, 1, 5), err.decode()
    assert read_log(log, repair=False)[2] is not None


@pytest.mark.parametrize("command", ["campaign", "sweep"])
def test_a_campaign_or_sweep_folder_in_use_is_refused(scenario, tmp_path, command):
    folder = tmp_path / "out"
    args = [command, scenario, "--runs", 1, "--workers", 0, "-o", folder, "--no-html"]
    if command == "sweep":
        args[2:2] = ["--set", "failure.cost=100,200"]
    with hold(folder):  # this test's process writes into it
        other = _start(args, tmp_path)
        out, err = other.communicate(timeout=300)
    assert other.returncode == 2, err.decode()
    assert f"{folder} is in use: process {os.getpid()} (`" in err.decode()
    assert {p.name for p in folder.iterdir()} <= {MARKER}  # nothing written, the lock file gone


# -- item 12: checked before any work, and no folder left behind ----------------------------------


@pytest.mark.parametrize("what", ["missing", "folder", "unreadable"])
def test_an_unreadable_stream_is_refused_before_the_model_is_built(scenario, tmp_path, what):
    obs = tmp_path / "obs.jsonl"
    if what == "folder":
        obs.mkdir()
    elif what == "unreadable":
        if os.geteuid() == 0:
            pytest.skip("root reads any file")
        obs.write_text("")
        obs.chmod(0)
    run = tmp_path / "run"
    r = cli("monitor", scenario, "--observations", obs, "-o", run, "--no-html")
    assert r.exit_code == 2, r.output
    assert f"error: {obs}: cannot read the observations: " in r.stderr
    assert "building" not in r.stderr  # before any work
    assert not run.exists()  # and no folder to --resume from


def test_a_resume_whose_logged_stream_is_gone_is_refused_before_any_work(scenario, mission, tmp_path):
    lines = _observations(mission)
    obs = tmp_path / "obs.jsonl"
    obs.write_bytes(b"".join(lines[:2]))
    run = tmp_path / "run"
    r = cli("monitor", scenario, "--observations", obs, "-o", run, "--no-html")
    assert r.exit_code in (5, 6), r.output  # paused
    obs.unlink()
    r = cli("monitor", scenario, "--log", run / "mission.jsonl", "--resume", "--no-html")
    assert r.exit_code == 2 and f"error: {obs}: cannot read the observations: " in r.stderr, r.output
    assert "building" not in r.stderr


def test_a_log_with_a_header_alone_is_nothing_to_keep(tmp_path):
    log = tmp_path / "mission.jsonl"
    log.write_text('{"kind": "header"}\n')
    assert not has_steps(log)
    log.write_text('{"kind": "header"}\n{"kind": "step", "t": 0')
    assert not has_steps(log)
    log.write_text('{"kind": "header"}\n{"kind": "step", "t": 0}\n')
    assert has_steps(log)
    assert not has_steps(tmp_path / "missing.jsonl")


def test_a_sweep_value_that_fails_names_the_set_option_and_leaves_no_folder(scenario, tmp_path):
    out = tmp_path / "sweep"
    r = cli("sweep", scenario, "--set", "failure.cots=1000", "--runs", 1, "--workers", 0, "-o", out, "--no-html")
    assert r.exit_code == 2, r.output
    assert "error: --set failure.cots=1000: field 'failure.cots': unknown key 'cots' in [failure]" in r.stderr
    assert "configs" not in r.stderr
    assert not out.exists()


def test_a_sweep_names_the_set_option_of_a_bad_value_among_several(scenario, tmp_path):
    out = tmp_path / "sweep"
    r = cli(
        "sweep", scenario, "--set", "failure.cost=100,-5", "--set", "verify.threshold=0.8,0.9", "-o", out, "--no-html"
    )
    assert r.exit_code == 2, r.output
    assert "error: --set failure.cost=-5 (with verify.threshold=0.8): field 'failure.cost': " in r.stderr
    assert not out.exists()


@pytest.mark.parametrize("command", ["campaign", "sweep"])
def test_a_campaign_or_sweep_that_fails_before_its_first_mission_leaves_no_folder(scenario, tmp_path, command):
    out = tmp_path / "out"
    args = [command, scenario, "--runs", 1, "--workers", 0, "--max-states", 10, "-o", out, "--no-html"]
    if command == "sweep":
        args[2:2] = ["--set", "failure.cost=100,200"]
    r = cli(*args)
    assert r.exit_code == 2 and "max-states" in r.stderr, r.output
    assert not out.exists()
