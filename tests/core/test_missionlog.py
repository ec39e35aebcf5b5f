"""Reading mission logs: torn last lines (repaired or only skipped), bad lines named by number,
the header and schema checks, and the helpers that strip bookkeeping and wall-clock fields."""

import json

import pytest

from twinguard.verifier.core import schemas
from twinguard.verifier.core.errors import LogError
from twinguard.verifier.core.missionlog import (
    CHAIN,
    GENESIS,
    VOLATILE,
    chained,
    drop_incomplete_tail,
    is_mission_log,
    read_log,
    strip_internal,
    strip_volatile,
)

HEADER = {"kind": "header", "schema": schemas.MISSION_LOG, "created": "2024-01-01T00:00:00+00:00", "scenario": "tiny"}


def _step(t, **kw):
    return {"kind": "step", "t": t, "time": f"2024-01-01T00:00:0{t}+00:00", "state": {"x": t}, **kw}


SUMMARY = {"kind": "summary", "time": "2024-01-01T00:01:00+00:00", "steps": 2, "outcome": "goal"}


def _chain(records):
    """The records as the monitor writes them: each with the hash of the one before and its own."""
    out, prev = [], GENESIS
    for r in records:
        r = chained(r, prev)
        prev = r["hash"]
        out.append(r)
    return out


def _write(path, records, tail=b""):
    data = b"".join(json.dumps(r).encode() + b"\n" for r in _chain(records)) + tail
    path.write_bytes(data)
    return data


def _unchained(rec):
    return {k: v for k, v in strip_internal(rec).items() if k not in CHAIN}


def test_a_complete_log_reads_back_with_line_numbers(tmp_path):
    log = tmp_path / "m.jsonl"
    _write(log, [HEADER, _step(0), _step(1), _step(2), SUMMARY])
    header, steps, summary, notes = read_log(log)
    assert notes == []
    assert _unchained(header) == HEADER and header["_line"] == 1
    assert [s["t"] for s in steps] == [0, 1, 2]
    assert [s["_line"] for s in steps] == [2, 3, 4]
    assert _unchained(summary) == SUMMARY and summary["_line"] == 5


def test_a_log_without_summary_has_none(tmp_path):
    log = tmp_path / "m.jsonl"
    _write(log, [HEADER, _step(0)])
    assert read_log(log)[2] is None


@pytest.mark.parametrize(
    "records, line, message",
    [
        # issue 24 item 5: a re-hashed log with two summaries rendered (the last one won)
        (
            [HEADER, _step(0), _step(1, status="goal"), SUMMARY, dict(SUMMARY, outcome="crash")],
            5,
            "line 5: a summary record after the summary on line 4",
        ),
        (
            [HEADER, _step(0), dict(SUMMARY, outcome="crash"), _step(1), SUMMARY],
            4,
            "line 4: a step record after the summary on line 3",
        ),
        # ... and a step after the goal
        (
            [HEADER, _step(0), _step(1, status="goal"), _step(2, status="goal"), SUMMARY],
            4,
            "line 4: a step after the mission ended (goal at t=1, line 3)",
        ),
        (
            [HEADER, _step(0, status="crash"), _step(1)],
            3,
            "line 3: a step after the mission ended (crash at t=0, line 2)",
        ),
        (
            [HEADER, _step(0), _step(1, status="flying"), SUMMARY],
            4,
            "line 4: a summary while the mission is still flying (t=1, line 3)",
        ),
        ([HEADER, SUMMARY], 2, "line 2: a summary without any step"),
        ([HEADER, _step(0), HEADER], 3, "line 3: a second header (the log's header is line 1)"),
        ([HEADER, _step(0), {"kind": "note", "text": "x"}], 3, "line 3: unknown record kind 'note'"),
    ],
)
def test_a_log_of_an_impossible_shape_is_refused_naming_the_line(tmp_path, records, line, message):
    """One check of a log's shape for every reader (report, --resume, campaigns): records after the
    summary, steps after a terminal state, a summary before the end."""
    log = tmp_path / "m.jsonl"
    _write(log, records)
    for repair in (True, False):
        with pytest.raises(LogError) as e:
            read_log(log, repair=repair)
        assert e.value.line == line and message in e.value.message, e.value.message


@pytest.mark.parametrize("tail", [b'{"kind": "step", "t": 2, "sta', b'{"kind": "step", "t": 2}'])
def test_torn_last_line_is_only_skipped_without_repair(tmp_path, tail):
    """Without a newline the last line was cut short, even when it happens to be valid JSON."""
    log = tmp_path / "m.jsonl"
    data = _write(log, [HEADER, _step(0), _step(1)], tail=tail)
    header, steps, summary, notes = read_log(log, repair=False)
    assert [s["t"] for s in steps] == [0, 1]
    assert len(notes) == 1 and "incomplete" in notes[0] and "m.jsonl" in notes[0]
    assert log.read_bytes() == data  # a stored run is never changed


@pytest.mark.parametrize("tail", [b'{"kind": "st', b'{"kind": "step", "t": 2}'])
def test_torn_last_line_is_dropped_only_when_the_resume_goes_on(tmp_path, tail):
    log = tmp_path / "m.jsonl"
    data = _write(log, [HEADER, _step(0), _step(1)], tail=tail)
    _, steps, _, notes = read_log(log, repair=True)
    assert [s["t"] for s in steps] == [0, 1]
    assert len(notes) == 1 and notes[0].startswith("dropped an incomplete last line")
    assert log.read_bytes() == data  # reading never changes the file (a refusal keeps it)
    assert drop_incomplete_tail(log) is True  # the resume, once every check passed
    assert log.read_bytes() == data[: len(data) - len(tail)]
    assert log.read_bytes().endswith(b"\n")
    assert read_log(log, repair=True)[3] == [] and drop_incomplete_tail(log) is False


def test_a_bad_line_in_the_middle_is_an_error_naming_its_line(tmp_path):
    log = tmp_path / "m.jsonl"
    lines = [json.dumps(r) for r in (HEADER, _step(0), _step(1), _step(2))]
    lines[2] = lines[2][:10]
    log.write_text("\n".join(lines) + "\n")
    for repair in (True, False):
        with pytest.raises(LogError, match="line 3 is not JSON") as e:  # before the chain
            read_log(log, repair=repair)
        assert e.value.line == 3 and e.value.file == str(log)
        assert str(e.value).startswith(f"{log}:3: ")
    assert log.read_text() == "\n".join(lines) + "\n"  # an error never truncates


@pytest.mark.parametrize("bad", ['[1, 2]', '{"t": 1}', '"step"'])
def test_json_that_is_not_a_record_is_named(tmp_path, bad):
    log = tmp_path / "m.jsonl"
    log.write_text(json.dumps(HEADER) + "\n" + json.dumps(_step(0)) + "\n" + bad + "\n")
    with pytest.raises(LogError, match="line 3 is not a mission-log record") as e:
        read_log(log)
    assert e.value.line == 3


@pytest.mark.parametrize("records", [[], [_step(0)], [dict(SUMMARY)]])
def test_a_log_must_start_with_a_header(tmp_path, records):
    log = tmp_path / "m.jsonl"
    _write(log, records)
    with pytest.raises(LogError, match="no header") as e:
        read_log(log)
    assert e.value.line == 1


@pytest.mark.parametrize("schema", [None, "twinguard.mission-log/3", schemas.REPORT])
def test_the_header_schema_is_checked(tmp_path, schema):
    log = tmp_path / "m.jsonl"
    header = {k: v for k, v in HEADER.items() if k != "schema"}
    if schema is not None:
        header["schema"] = schema
    _write(log, [header, _step(0)])
    with pytest.raises(LogError, match="unknown log schema") as e:
        read_log(log)
    assert e.value.line == 1


def test_steps_must_count_up_from_zero(tmp_path):
    log = tmp_path / "m.jsonl"
    _write(log, [HEADER, _step(0), _step(2)])
    with pytest.raises(LogError, match="step t=2 where t=1 was expected") as e:
        read_log(log)
    assert e.value.line == 3
    _write(log, [HEADER, _step(1)])
    with pytest.raises(LogError, match="t=0 was expected"):
        read_log(log)


def _plain(path, records):
    path.write_text("".join(json.dumps(r) + "\n" for r in records))


@pytest.mark.parametrize("edit", ["value", "removed", "inserted", "swapped", "rehashed_one"])
def test_the_hash_chain_names_the_first_line_that_breaks_it(tmp_path, edit):
    log = tmp_path / "m.jsonl"
    recs = _chain([HEADER, _step(0), _step(1), _step(2), SUMMARY])
    if edit == "value":
        recs[2]["state"] = {"x": 99}  # the record's own hash no longer matches
        broken = 3
    elif edit == "removed":
        del recs[2]  # step 2's prev is not step 0's hash
        broken = 3
    elif edit == "inserted":
        recs.insert(2, dict(recs[1]))
        broken = 3
    elif edit == "swapped":
        recs[2], recs[3] = recs[3], recs[2]
        broken = 3
    else:  # an edit with its own hash recomputed
        recs[2] = chained({**recs[2], "state": {"x": 99}}, recs[1]["hash"])
        broken = 4  # the next record's prev breaks
    _plain(log, recs)
    with pytest.raises(LogError) as e:
        read_log(log, repair=False)
    assert e.value.line == broken and e.value.file == str(log)


def test_a_log_of_schema_1_has_no_chain_and_reads_with_a_note(tmp_path):
    log = tmp_path / "m.jsonl"
    _plain(log, [dict(HEADER, schema=schemas.MISSION_LOG_1), _step(0), _step(1)])
    header, steps, _, notes = read_log(log, repair=False)
    assert [s["t"] for s in steps] == [0, 1]
    assert any("without a hash chain" in n for n in notes)
    assert is_mission_log(log)


def test_a_missing_log_is_a_log_error(tmp_path):
    with pytest.raises(LogError, match="cannot read the mission log"):
        read_log(tmp_path / "absent.jsonl")


def test_is_mission_log(tmp_path):
    good = tmp_path / "good.jsonl"
    _write(good, [HEADER])
    assert is_mission_log(good)
    cases = {
        "report.json": json.dumps({"schema": schemas.REPORT}) + "\n",
        "list.json": "[1, 2]\n",
        "text.txt": "hello\n",
        "empty.jsonl": "",
        "step_first.jsonl": json.dumps(_step(0)) + "\n" + json.dumps(HEADER) + "\n",
    }
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
        assert not is_mission_log(tmp_path / name), name
    (tmp_path / "binary").write_bytes(b"\xff\xfe\x00garbage\n")
    assert not is_mission_log(tmp_path / "binary")
    assert not is_mission_log(tmp_path / "absent.jsonl")
    assert not is_mission_log(tmp_path)  # a folder


def test_strip_internal_removes_only_the_line_number():
    rec = {"kind": "step", "t": 0, "time": "x", "_line": 7}
    assert strip_internal(rec) == {"kind": "step", "t": 0, "time": "x"}
    assert rec["_line"] == 7  # the input is not changed


def test_strip_volatile_removes_wall_clock_fields_at_every_depth():
    assert set(VOLATILE) == {"time", "timings", "created"}
    rec = {
        "kind": "step",
        "t": 3,
        "time": "now",
        "_line": 4,
        "created": "then",
        "plan": {"timings": {"check": 0.1}, "value": 0.5, "nested": [{"time": 1, "keep": 2}, 3]},
    }
    assert strip_volatile(rec) == {"kind": "step", "t": 3, "plan": {"value": 0.5, "nested": [{"keep": 2}, 3]}}
    assert "time" in rec and "timings" in rec["plan"]  # the input is not changed
    assert strip_volatile([{"time": 1}, "time"]) == [{}, "time"]


def test_strip_volatile_removes_the_chain_that_covers_the_wall_clock_fields():
    rec = chained({"kind": "step", "t": 0, "time": "now"}, GENESIS)
    assert strip_volatile(rec) == {"kind": "step", "t": 0}


def test_two_logs_differing_only_in_wall_clock_compare_equal_after_stripping(tmp_path):
    a, b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    _write(a, [HEADER, _step(0), _step(1)])
    _write(b, [dict(HEADER, created="2030-01-01"), _step(0, time="later"), _step(1, time="later")])
    ra, rb = read_log(a), read_log(b)
    assert ra[0] != rb[0]
    assert strip_volatile([ra[0]] + ra[1]) == strip_volatile([rb[0]] + rb[1])
    _write(b, [HEADER, _step(0), _step(1, state={"x": 9})])
    assert strip_volatile(read_log(a)[1]) != strip_volatile(read_log(b)[1])
