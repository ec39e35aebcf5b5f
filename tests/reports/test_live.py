"""The live page (issue 28): ``twinguard monitor --serve`` watched in a real headless browser while
the test feeds the observations one line at a time, ``twinguard serve`` on stored runs and
campaigns, the server's read-only and path rules, its headers, and the errors (exit 2).

Every server here is a real process (the monitor's child, or ``python -m twinguard serve``); each
test stops what it starts, by PID, and checks that the port is closed afterwards."""

from __future__ import annotations

import http.client
import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tests.reports.test_html_report import ARTIFACTS, browser  # noqa: F401  (the browser fixture)
from tests.support import one_worker, write_scenario
from twinguard.reports.live import LogFollower, parse_address
from twinguard.verifier.core.errors import UsageError

# the module's fixtures (a flown mission, a campaign, a sweep: each a twinguard process) and its
# browser are built once, on one pytest-xdist worker
pytestmark = one_worker(__name__)

# a 5 x 5 grid, one target: planned safely at t = 0 and 1; the damage observed at t = 2 leaves no
# scheduler that meets the threshold (a no_safe_scheduler alert); then on to the goal at t = 8
WATCH = dict(name="watch", width=5, height=5, targets=((4, 4),), failure_level=4, failure_cost=2000, threshold=0.8)
PATH = [
    ("gentle_east", 1, 0, 0, 0, 0),
    ("gentle_east", 2, 0, 1, 1, 0),
    ("gentle_east", 3, 0, 1, 1, 0),
    ("gentle_east", 4, 0, 1, 1, 0),
    ("gentle_north", 4, 1, 1, 1, 0),
    ("gentle_north", 4, 2, 1, 1, 0),
    ("gentle_north", 4, 3, 1, 1, 0),
    ("gentle_north", 4, 4, 1, 1, 1),
]
ALERT_AT = 2
SHOTS = {"mission": "live-mission-screenshot.png", "campaign": "live-campaign-screenshot.png"}


def _line(step) -> str:
    action, x, y, z1, z2, k = step
    return json.dumps({"action": action, "next": {"x": x, "y": y, "k": k, "z1": z1, "z2": z2}}) + "\n"


class _Twinguard:
    """``python -m twinguard ARGS`` in a process of its own; its stderr is read as it comes."""

    def __init__(self, *args, stdin: bool = False, env: dict | None = None):
        env = {**(env or os.environ), "NO_COLOR": "1"}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "twinguard", *map(str, args)],
            stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.err: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.err.append(line)
            self.lines.put(line)

    def url(self, timeout: float = 120) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                line = self.lines.get(timeout=0.5)
            except queue.Empty:
                assert self.proc.poll() is None, f"the command ended: {''.join(self.err)}"
                continue
            if line.startswith("live page: "):
                return line.split()[2]
        raise AssertionError(f"no URL on stderr: {''.join(self.err)}")

    def feed(self, text: str) -> None:
        self.proc.stdin.write(text)
        self.proc.stdin.flush()

    def wait(self, timeout: float = 120) -> int:
        code = self.proc.wait(timeout)
        self.proc.stdout.close()
        return code

    def stop(self) -> None:
        """End it by its PID (SIGINT, as Ctrl-C), if it still runs."""
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                os.kill(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)
        for f in (self.proc.stdin, self.proc.stdout):
            if f:
                f.close()


def _port(url: str) -> int:
    return int(url.rstrip("/").rsplit(":", 1)[1])


def _closed(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) != 0


def _until(check, what: str, timeout: float = 60):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = check()
        if got:
            return got
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def _text(browser, element_id: str) -> str:  # noqa: F811
    return browser.execute_script(f"return document.getElementById('{element_id}').textContent;")


def _alerts(browser):  # noqa: F811
    return browser.execute_script(
        "return Array.from(document.querySelectorAll('#alerts li')).map(li => [li.dataset.kind, li.dataset.t]);"
    )


def _severe(browser):  # noqa: F811
    return [e for e in browser.get_log("browser") if e.get("level") == "SEVERE"]


def _shot(browser, name: str) -> Path:  # noqa: F811
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    height = browser.execute_script("return document.documentElement.scrollHeight;")
    browser.set_window_size(1280, max(800, min(int(height), 3000)))
    time.sleep(0.3)
    path = ARTIFACTS / name
    assert browser.save_screenshot(str(path))
    browser.set_window_size(1280, 1000)
    from PIL import Image  # (matplotlib's dependency) 256 colours: a small PNG for the README

    with Image.open(path) as shot:
        shot.convert("RGB").quantize(colors=256).save(path, optimize=True)
    assert 10000 < path.stat().st_size < 200_000
    return path


@pytest.fixture(scope="module")
def watch(tmp_path_factory) -> Path:
    return write_scenario(tmp_path_factory.mktemp("live-scenario"), **WATCH)


@pytest.fixture(scope="module")
def flown(tmp_path_factory, watch) -> Path:
    """A finished mission (the whole PATH, to the goal), with its policy maps."""
    out = tmp_path_factory.mktemp("live-flown") / "run"
    stream = out.parent / "path.jsonl"
    stream.write_text("".join(_line(s) for s in PATH))
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "twinguard",
            "monitor",
            watch,
            "--observations",
            stream,
            "--out",
            out,
            "-q",
            "--no-html",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 5, r.stderr  # the goal, with an alert on the way
    return out


@pytest.fixture
def served(flown):
    """``twinguard serve`` on the finished mission: its URL (stopped after the test)."""
    server = _Twinguard("serve", flown)
    url = server.url()
    yield url
    server.stop()
    assert server.proc.returncode == 0, "".join(server.err)
    assert _closed(_port(url))


# --------------------------------------------------------------------------------------------
# the mission watched while it is flown


def test_monitor_serve_shows_each_step_after_its_line_is_written(tmp_path, watch, browser):  # noqa: F811
    out = tmp_path / "run"
    args = ("monitor", watch, "--observations", "-", "--out", out, "--serve", "--no-html", "--json", "-q")
    mon = _Twinguard(*args, stdin=True)
    try:
        url = mon.url()
        assert url.startswith("http://127.0.0.1:")
        browser.get(url)
        _until(lambda: _text(browser, "now") == "t = 0", "t = 0 (the plan under the prior)")
        assert _alerts(browser) == []
        for t, step in enumerate(PATH, start=1):
            assert _text(browser, "now") == f"t = {t - 1}", "a step appeared before its line was written"
            if t == ALERT_AT:
                assert _alerts(browser) == [], "the alert appeared before its step"
            mon.feed(_line(step))
            _until(lambda t=t: _text(browser, "now") == f"t = {t}", f"t = {t} on the page")
            if t == ALERT_AT:
                _until(lambda: _alerts(browser) == [["no_safe_scheduler", str(ALERT_AT)]], "the alert")
                assert "1 of 4 (failure)" in _text(browser, "damage")  # the damage observed at this step
                text = browser.execute_script("return document.querySelector('#alerts li').textContent;")
                assert "no_safe_scheduler" in text and "no scheduler meets" in text
            if t == 3:  # a reload mid-mission: the page gets the whole mission so far again
                browser.refresh()
                _until(lambda: _text(browser, "now") == "t = 3", "t = 3 after the reload")
                assert _alerts(browser) == [["no_safe_scheduler", str(ALERT_AT)]]
                track = browser.execute_script("return document.querySelectorAll('#map .track-dot').length;")
                assert track == 3  # one dot per observed move, all replayed
        mon.proc.stdin.close()  # the goal was reached: the monitor reads the stream to its end
        _until(lambda: _text(browser, "outcome").startswith("Mission over: goal after 8 steps"), "the summary")
        _until(lambda: "mission over" in _text(browser, "connection"), "the end of the stream")
        # the current policy map (the policy_*.json files beside the log) is drawn on the map
        caption = _text(browser, "policy-caption")
        assert "policy_final.json" in caption or "policy_t0.json" in caption
        dots = browser.execute_script("return document.querySelectorAll('#safety circle.dot').length;")
        assert dots == len(PATH)  # one point per planned step: t = 0 .. 7 (t = 8 is the goal)
        assert not _severe(browser), _severe(browser)
        summary = json.loads(mon.proc.stdout.read())  # stdout carries the result alone
        assert summary["outcome"] == "goal" and summary["alerts"] == 1
        code = mon.wait()
        assert code == 5, "".join(mon.err)  # the goal, with an alert
        assert _closed(_port(url)), "the port is still open after the mission ended"
        # the page replays the stored mission with its slider
        browser.execute_script(
            "const s = document.getElementById('slider'); s.value = '1'; s.dispatchEvent(new Event('input'));"
        )
        _until(lambda: _text(browser, "now") == "t = 1", "the slider at t = 1")
        assert _alerts(browser) == []
        assert not browser.find_element("id", "follow").is_selected()
    finally:
        mon.stop()


def test_ctrl_c_stops_the_mission_and_its_server(tmp_path):
    # the paper's 40-step mission, simulated, interrupted while it flies (not while it waits on a
    # stream pipe: once Storm has run, Python's SIGINT handler carries SA_RESTART -- Storm saves and
    # restores it with signal() -- so a blocked read is resumed, not interrupted; a separate issue)
    out = tmp_path / "run"
    mon = _Twinguard("monitor", "uav_delivery", "--out", out, "--serve", "-q", "--no-html")
    try:
        url = mon.url()
        _until(lambda: (out / "policy_t0.json").is_file(), "the first step", 120)
        _, _, body = _request(url, path="/files/policy_t0.json")
        assert json.loads(body)["schema"] == "twinguard.policy-map/1"  # written beside the log, served
        os.kill(mon.proc.pid, signal.SIGINT)
        assert mon.wait(60) == 130
        assert "interrupted" in "".join(mon.err)
        assert '"kind":"summary"' not in (out / "mission.jsonl").read_text()  # stopped mid-mission
        assert _closed(_port(url)), "the port is still open after Ctrl-C"
    finally:
        mon.stop()


# --------------------------------------------------------------------------------------------
# twinguard serve: stored runs and campaigns


@pytest.fixture(scope="module")
def campaign(tmp_path_factory, watch) -> Path:
    out = tmp_path_factory.mktemp("live-campaign") / "campaign"
    small = write_scenario(
        out.parent, name="small", width=4, height=4, targets=((3, 3),), true_gen=0.08, true_agg=0.3, failure_level=3
    )
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "twinguard",
            *map(str, ("campaign", small, "--runs", 3, "--workers", 0, "--out", out, "-q")),
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode in (0, 1, 5, 6), r.stderr
    return out


def test_serve_lists_a_campaigns_missions_and_opens_one(campaign, browser):  # noqa: F811
    from selenium.webdriver.common.by import By

    server = _Twinguard("serve", campaign)
    try:
        url = server.url()
        browser.get(url)
        rows = _until(lambda: browser.find_elements(By.CSS_SELECTOR, "#listing tbody tr"), "the missions")
        names = [r.get_attribute("data-log") for r in rows]
        assert names == ["mission-seed0.jsonl", "mission-seed1.jsonl", "mission-seed2.jsonl"]
        stored = json.loads((campaign / "campaign.json").read_text())
        outcomes = [r.find_elements(By.TAG_NAME, "td")[3].text for r in rows]
        assert outcomes == [m["outcome"] for m in stored["missions"]]
        assert _text(browser, "title") == "campaign small"
        assert not _severe(browser), _severe(browser)
        _shot(browser, SHOTS["campaign"])
        rows[1].find_element(By.TAG_NAME, "a").click()
        steps = stored["missions"][1]["steps"]
        _until(lambda: _text(browser, "now") == f"t = {steps}", "the mission's last step")
        assert browser.current_url.endswith("/mission/mission-seed1.jsonl")
        _until(lambda: _text(browser, "outcome").startswith("Mission over: "), "the mission's summary")
        alerts = sum(1 for line in (campaign / "mission-seed1.jsonl").open() if '"alert":{' in line)
        assert len(_alerts(browser)) == alerts
        assert not _severe(browser), _severe(browser)
    finally:
        server.stop()
    assert server.proc.returncode == 0
    assert _closed(_port(url))


def test_serve_replays_a_stored_mission(flown, served, browser):  # noqa: F811
    browser.get(served)
    _until(lambda: _text(browser, "now") == f"t = {len(PATH)}", "the last step")
    _until(lambda: "policy_final.json" in _text(browser, "policy-caption"), "the final policy map")
    assert _alerts(browser) == [["no_safe_scheduler", str(ALERT_AT)]]
    posteriors = browser.execute_script(
        "return Array.from(document.querySelectorAll('#posteriors figure')).map(f => f.dataset.parameter);"
    )
    assert posteriors == ["q_gen", "q_agg"]
    assert not _severe(browser), _severe(browser)
    browser.execute_script(
        "const s = document.getElementById('slider'); s.value = '4'; s.dispatchEvent(new Event('input'));"
    )
    _until(lambda: _text(browser, "now") == "t = 4", "the slider at t = 4")
    _shot(browser, SHOTS["mission"])


# --------------------------------------------------------------------------------------------
# the server's rules, over plain HTTP


def _request(url: str, method: str = "GET", path: str = "/", headers: dict | None = None):
    conn = http.client.HTTPConnection("127.0.0.1", _port(url), timeout=30)
    try:
        headers = headers or {}
        conn.putrequest(method, path, skip_host="Host" in headers, skip_accept_encoding=True)
        for k, v in headers.items():
            conn.putheader(k, v)
        conn.endheaders()
        resp = conn.getresponse()
        return resp.status, dict(resp.getheaders()), resp.read()
    finally:
        conn.close()


def test_the_server_answers_only_get_and_head(served):
    for method in ("POST", "PUT", "DELETE", "PATCH", "OPTIONS", "BREW"):
        status, headers, _ = _request(served, method, "/")
        assert status == 405, method
        assert headers["Allow"] == "GET, HEAD"
    status, headers, body = _request(served, "HEAD", "/")
    assert status == 200 and body == b"" and int(headers["Content-Length"]) > 0


def test_the_server_refuses_paths_outside_the_folder(served, flown):
    outside = flown.parent / "secret.json"
    outside.write_text("{}")
    link = flown / "link.json"
    link.symlink_to(outside)
    try:
        for path in ("/files/../secret.json", "/files/%2e%2e/secret.json", "/files/link.json", "/files//etc/passwd"):
            status, _, body = _request(served, path=path)
            assert status in (403, 404), path
            assert b"{}" != body
        assert _request(served, path="/files/../secret.json")[0] == 403
        assert _request(served, path="/mission/../path.jsonl")[0] == 403
        assert _request(served, path="/files/.twinguard")[0] == 404  # not a kind of file that is served
        assert _request(served, path="/static/routes.py")[0] == 404
        assert _request(served, path="/files/policy_t0.json")[0] == 200
    finally:
        link.unlink()


def test_every_answer_carries_the_security_headers(served):
    for path in ("/", "/static/mission.js", "/files/policy_t0.json", "/nothing"):
        _, headers, _ = _request(served, path=path)
        csp = headers["Content-Security-Policy"]
        assert "default-src 'none'" in csp and "script-src 'self'" in csp and "connect-src 'self'" in csp
        assert "unsafe-inline" not in csp
        assert headers["X-Content-Type-Options"] == "nosniff"
    # a page elsewhere that reaches the server through another name (DNS rebinding) is refused
    assert _request(served, headers={"Host": "evil.example:80"})[0] == 421


def test_serve_needs_no_storm(flown, tmp_path):
    from tests.cli.test_without_storm import _no_storm_env

    server = _Twinguard("serve", flown, env=_no_storm_env(tmp_path))
    try:
        url = server.url()
        status, _, body = _request(url, path="/events/log/")
        assert status == 200 and body.count(b"event: record") == len((flown / "mission.jsonl").read_text().splitlines())
    finally:
        server.stop()
    assert server.proc.returncode == 0, "".join(server.err)


def test_the_event_stream_replays_the_log_and_honours_last_event_id(served, flown):
    lines = (flown / "mission.jsonl").read_text().splitlines()

    def events(headers=None):
        status, hdrs, body = _request(served, path="/events/log/", headers=headers)
        assert status == 200 and hdrs["Content-Type"].startswith("text/event-stream")
        out = []
        for block in body.decode().split("\n\n"):
            fields = dict(line.split(": ", 1) for line in block.splitlines() if ": " in line)
            if fields.get("event") == "record":
                out.append((int(fields["id"]), json.loads(fields["data"])))
            elif "event" in fields:
                out.append((None, fields["event"]))
        return out

    every = events()
    records = [e for e in every if e[0] is not None]
    assert [i for i, _ in records] == list(range(1, len(lines) + 1))
    assert [r for _, r in records] == [json.loads(line) for line in lines]  # what the log holds
    assert every[-1] == (None, "end")
    later = [e for e in events({"Last-Event-ID": "5"}) if e[0] is not None]
    assert [i for i, _ in later] == list(range(6, len(lines) + 1))


# --------------------------------------------------------------------------------------------
# bad input: exit 2 and a message


def _run(*args, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "twinguard", *map(str, args)], capture_output=True, text=True, timeout=timeout
    )


def test_serve_refuses_a_folder_that_is_not_a_run(tmp_path):
    (tmp_path / "notes.txt").write_text("nothing to see")
    r = _run("serve", tmp_path)
    assert r.returncode == 2
    assert "is not a twinguard run" in r.stderr and "Traceback" not in r.stderr
    r = _run("serve", tmp_path / "missing")
    assert r.returncode == 2 and "does not exist" in r.stderr
    r = _run("serve", tmp_path, "--port", "http")
    assert r.returncode == 2 and "is not a port number" in r.stderr


def test_a_port_in_use_is_exit_2(flown, watch, tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = _run("serve", flown, "--port", port)
        assert r.returncode == 2, r.stderr
        assert f"cannot listen on 127.0.0.1:{port}" in r.stderr and "Traceback" not in r.stderr
        out = tmp_path / "run"
        r = _run("monitor", watch, "--observations", "-", "--out", out, "--serve", f"127.0.0.1:{port}", "-q")
        assert r.returncode == 2, r.stderr
        assert f"cannot listen on 127.0.0.1:{port}" in r.stderr
        assert not out.exists()  # a run that failed before its first record leaves no folder


def test_binding_beyond_loopback_says_the_page_is_reachable_from_the_network(flown):
    server = _Twinguard("serve", flown, "--port", "0.0.0.0:0")
    try:
        url = server.url()
        _until(lambda: any("reachable from the network" in line for line in server.err), "the warning", 30)
        assert _request(url, path="/", headers={"Host": f"192.0.2.1:{_port(url)}"})[0] == 200
    finally:
        server.stop()
    assert _closed(_port(url))


def test_addresses():
    assert parse_address(None).host == "127.0.0.1" and parse_address(None).port == 0
    assert (parse_address("8000").host, parse_address("8000").port) == ("127.0.0.1", 8000)
    assert parse_address(":8000").port == 8000
    a = parse_address("[::1]:9000")
    assert (a.host, a.port, a.loopback) == ("::1", 9000, True)
    assert not parse_address("0.0.0.0:1").loopback and parse_address("localhost:1").loopback
    for bad in ("70000", "::1:80", "[::1]", "a b:80", "x:"):
        with pytest.raises(UsageError):
            parse_address(bad)


# --------------------------------------------------------------------------------------------
# following a log as it is written


def test_the_follower_waits_for_each_line_to_be_complete(flown, tmp_path):
    lines = (flown / "mission.jsonl").read_bytes().splitlines(keepends=True)
    log = tmp_path / "mission.jsonl"
    follower = LogFollower(log)
    assert follower.poll() == []  # not written yet
    log.write_bytes(lines[0] + lines[1][:20])
    got = follower.poll()
    assert [(r.line, r.kind) for r in got] == [(1, "header")]
    with log.open("ab") as f:
        f.write(lines[1][20:])
    assert [(r.line, r.kind) for r in follower.poll()] == [(2, "step")]
    with log.open("ab") as f:
        f.writelines(lines[2:])
    rest = follower.poll()
    assert [r.line for r in rest] == list(range(3, len(lines) + 1))
    assert follower.finished and rest[-1].kind == "summary"
    assert [json.loads(r.text) for r in got + rest][-1] == json.loads(lines[-1])


def test_the_follower_stops_at_a_changed_record_and_notices_a_rewrite(flown, tmp_path):
    lines = (flown / "mission.jsonl").read_bytes().splitlines(keepends=True)
    log = tmp_path / "mission.jsonl"
    changed = lines[3].replace(b'"cumulative_cost":', b'"cumulative_cost":1', 1)
    log.write_bytes(b"".join(lines[:3]) + changed + b"".join(lines[4:]))
    follower = LogFollower(log)
    assert [r.line for r in follower.poll()] == [1, 2, 3]
    assert "line 4 was changed after it was written" in follower.problem
    log.write_bytes(b"".join(lines[:5]))
    follower = LogFollower(log)
    assert len(follower.poll()) == 5
    log.write_bytes(b"".join(lines[:2]))  # a new mission in the same place
    assert follower.poll() == [] and follower.reset


def test_serve_follows_a_log_another_process_writes(flown, tmp_path, browser):  # noqa: F811
    lines = (flown / "mission.jsonl").read_text().splitlines(keepends=True)
    run = tmp_path / "growing"
    run.mkdir()
    log = run / "mission.jsonl"
    log.write_text("".join(lines[:3]))  # the header, t = 0 and t = 1
    server = _Twinguard("serve", run)
    try:
        browser.get(server.url())
        _until(lambda: _text(browser, "now") == "t = 1", "t = 1")
        assert "live" in _text(browser, "connection")
        with log.open("a") as f:
            f.write(lines[3][:50])  # half a line: not a record yet
            f.flush()
            time.sleep(1.0)
            assert _text(browser, "now") == "t = 1"
            f.write(lines[3][50:])
        _until(lambda: _text(browser, "now") == "t = 2", "t = 2 once its line is complete")
        with log.open("a") as f:
            f.writelines(lines[4:])
        _until(lambda: _text(browser, "now") == f"t = {len(PATH)}", "the last step")
        _until(lambda: "mission over" in _text(browser, "connection"), "the summary")
    finally:
        server.stop()


def test_everything_the_page_shows_is_escaped(flown, tmp_path, browser):  # noqa: F811
    from twinguard.verifier.core.missionlog import GENESIS, chained

    evil = '<img src=x id="injected" onerror="document.title=1">&amp;<script>window.bad=1</script>'
    recs = [json.loads(line) for line in (flown / "mission.jsonl").read_text().splitlines()]
    recs[0]["scenario"]["name"] = evil
    step = next(r for r in recs if r.get("alert"))
    step["alert"] = {"kind": evil, "message": evil}
    run = tmp_path / "evil"
    run.mkdir()
    prev, out = GENESIS, []
    for r in recs:  # a log with a valid chain whose texts are markup
        r = chained({k: v for k, v in r.items() if k not in ("prev", "hash")}, prev)
        prev = r["hash"]
        out.append(json.dumps(r) + "\n")
    (run / "mission.jsonl").write_text("".join(out))
    server = _Twinguard("serve", run)
    try:
        browser.get(server.url())
        _until(lambda: _text(browser, "now") == f"t = {len(PATH)}", "the last step")
        assert _text(browser, "title") == evil
        assert _alerts(browser) == [[evil, str(step["t"])]]
        assert browser.execute_script("return document.getElementById('injected') === null && !window.bad;")
    finally:
        server.stop()


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("live-sweep") / "sweep"
    small = write_scenario(
        out.parent, name="small", width=4, height=4, targets=((3, 3),), true_gen=0.08, true_agg=0.3, failure_level=3
    )
    args = ("sweep", small, "--set", "failure.cost=100,300", "--runs", 1, "--workers", 0, "--out", out, "-q")
    r = subprocess.run(
        [sys.executable, "-m", "twinguard", *map(str, args)], capture_output=True, text=True, timeout=900
    )
    assert r.returncode in (0, 1, 5, 6), r.stderr
    return out


def test_serve_lists_a_sweeps_configurations_and_their_campaigns(sweep, browser):  # noqa: F811
    from selenium.webdriver.common.by import By

    server = _Twinguard("serve", sweep)
    try:
        browser.get(server.url())
        rows = _until(lambda: browser.find_elements(By.CSS_SELECTOR, "#listing tbody tr"), "the configurations")
        assert [r.get_attribute("data-folder") for r in rows] == ["failure.cost=100", "failure.cost=300"]
        assert _text(browser, "title") == "sweep small"
        rows[1].find_element(By.TAG_NAME, "a").click()
        missions = _until(lambda: browser.find_elements(By.CSS_SELECTOR, "#listing tbody tr[data-log]"), "missions")
        assert [m.get_attribute("data-log") for m in missions] == ["failure.cost=300/mission-seed0.jsonl"]
        missions[0].find_element(By.TAG_NAME, "a").click()
        _until(lambda: _text(browser, "outcome").startswith("Mission over: "), "the mission's summary")
        assert browser.find_element(By.ID, "up").get_attribute("href").endswith("/campaign/failure.cost%3D300/")
        assert not _severe(browser), _severe(browser)
    finally:
        server.stop()


def test_the_wheel_ships_every_asset_the_server_serves():
    import tomllib

    from twinguard.reports.live import routes

    root = Path(__file__).resolve().parents[2]
    globs = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    shipped = {p.name for g in globs["twinguard.reports.live"] for p in (root / "reports" / "live").glob(g)}
    assert shipped == set(routes.ASSETS) == {p.name for p in routes.ASSETS_DIR.iterdir()}


def test_the_server_is_spawned_where_this_process_may_not_fork(flown):
    from twinguard.reports.live import Address, start

    gate = threading.Event()
    other = threading.Thread(target=gate.wait)  # another Python thread: this process may not fork
    other.start()
    try:
        server = start(flown, Address("127.0.0.1", 0), log=flown / "mission.jsonl")
    finally:
        gate.set()
        other.join()
    try:
        assert type(server.process).__name__ == "SpawnProcess"
        status, _, body = _request(server.url, path="/events/log/")
        assert status == 200 and body.rstrip().endswith(b"event: end\ndata: {\"message\": \"the mission is over\"}")
    finally:
        server.stop()
    assert not server.process.is_alive() and _closed(server.address.port)


def test_a_listing_reads_nothing_outside_the_folder(flown, tmp_path):
    from twinguard.reports.live import open_site
    from twinguard.reports.live.site import Listings, Refused

    camp = tmp_path / "campaign"
    camp.mkdir()
    log = (flown / "mission.jsonl").read_bytes()
    for seed in (0, 1):
        (camp / f"mission-seed{seed}.jsonl").write_bytes(log)
    outside = tmp_path / "elsewhere.jsonl"
    outside.write_bytes(log)
    (camp / "mission-seed2.jsonl").symlink_to(outside)
    site = open_site(camp)
    assert site.kind == "campaign"
    doc = Listings(site).listing("")
    assert [m["log"] for m in doc["missions"]] == ["mission-seed0.jsonl", "mission-seed1.jsonl"]
    assert doc["missions"][0]["outcome"] == "goal" and doc["missions"][0]["alerts"] == 1
    with pytest.raises(Refused) as refused:
        site.mission_log("mission-seed2.jsonl")
    assert refused.value.status == 403
