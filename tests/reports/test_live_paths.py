"""The crash paths of the current plan on the live page: ``monitor --explain-steps`` writes each
planned step's explanation file beside the log -- the very file ``twinguard explain RUN --step T
-k 3`` writes -- and the page, fed by the server as each file appears, lists the step's paths with
the file's probabilities and draws them on the map; a step without one shows none. In a real
headless browser against real processes (stopped by PID)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.reports.test_html_report import browser  # noqa: F401  (the browser fixture)
from tests.reports.test_live import PATH, WATCH, _closed, _line, _port, _severe, _text, _Twinguard, _until
from tests.support import write_scenario
from twinguard.verifier.core.options import STEP_PATHS
from twinguard.verifier.planning.explain_runs import step_file


@pytest.fixture(scope="module")
def watch(tmp_path_factory) -> Path:
    return write_scenario(tmp_path_factory.mktemp("paths-scenario"), **WATCH)


def _monitor(watch: Path, out: Path, *extra) -> subprocess.CompletedProcess:
    stream = out.parent / "path.jsonl"
    stream.write_text("".join(_line(s) for s in PATH))
    args = ["monitor", watch, "--observations", stream, "--out", out, "-q", "--no-html", *extra]
    r = subprocess.run(
        [sys.executable, "-m", "twinguard", *map(str, args)], capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 5, r.stderr  # the goal, with an alert on the way (as in test_live)
    return r


def _doc(path: Path) -> dict:
    doc = json.loads(path.read_text())
    doc.pop("timings")  # wall-clock seconds: the one field two runs of the same explanation differ in
    return doc


def _listed(browser):  # noqa: F811
    return browser.execute_script(
        "return Array.from(document.querySelectorAll('#crash-paths li'))"
        ".map(li => [Number(li.dataset.t), Number(li.dataset.probability)]);"
    )


def _drawn(browser) -> int:  # noqa: F811
    return browser.execute_script("return document.querySelectorAll('#map polyline.crash-path').length;")


def _expected(out: Path, t: int) -> list:
    doc = json.loads((out / step_file(t)).read_text())
    return [[t, p["probability"]["value"]] for p in doc["paths"]]


def _slide(browser, t: int) -> None:  # noqa: F811
    browser.execute_script(
        f"const s = document.getElementById('slider'); s.value = '{t}'; s.dispatchEvent(new Event('input'));"
    )
    _until(lambda: _text(browser, "now") == f"t = {t}", f"the slider at t = {t}")


def test_explain_steps_writes_what_explain_step_writes(tmp_path, watch):
    out = tmp_path / "run"
    _monitor(watch, out, "--explain-steps")
    steps = [json.loads(x) for x in (out / "mission.jsonl").read_text().splitlines()]
    planned = [r["t"] for r in steps if r.get("kind") == "step" and r.get("plan")]
    assert planned == list(range(len(PATH)))  # t = 8 is the goal: nothing planned, nothing explained
    assert sorted(p.name for p in out.glob("explanation-t*.json")) == sorted(step_file(t) for t in planned)
    # t = 0 (its policy from policy_t0.json), t = 2 (violated: with a witness), t = 5 (re-planned),
    # the last planned step (its policy from policy_final.json, written after it was flown)
    for t in (0, 2, 5, planned[-1]):
        mine = out / f"cli-t{t}.json"
        r = subprocess.run(
            [sys.executable, "-m", "twinguard", "explain", out, "--step", str(t), "-k", str(STEP_PATHS), "-o", mine],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert r.returncode == 0, r.stderr
        written = _doc(out / step_file(t))
        assert written == _doc(mine), f"step {t}"
        assert written["k"] == STEP_PATHS and written["subject"]["step"] == t
        assert len(written["paths"]) == (STEP_PATHS if t < 6 else 0)  # one move from the goal: no crash
    assert _doc(out / step_file(2))["witness"]["confirmed"]
    assert "policy_t0.json" in _doc(out / step_file(0))["subject"]["scheduler"]["source"]
    assert "policy_final.json" in _doc(out / step_file(planned[-1]))["subject"]["scheduler"]["source"]


def test_without_explain_steps_nothing_is_written(tmp_path, watch):
    out = tmp_path / "run"
    _monitor(watch, out)
    assert not list(out.glob("explanation-t*.json"))


def test_the_live_page_shows_each_steps_crash_paths_once_its_file_is_written(tmp_path, watch, browser):  # noqa: F811
    out = tmp_path / "run"
    args = ("monitor", watch, "--observations", "-", "--out", out, "--serve", "--explain-steps", "--no-html", "-q")
    mon = _Twinguard(*args, stdin=True)
    try:
        url = mon.url()
        browser.get(url)
        for t in range(len(PATH) + 1):
            if t > 0:
                assert not (out / step_file(t)).exists(), "explained before its line was written"
                mon.feed(_line(PATH[t - 1]))
            _until(lambda t=t: _text(browser, "now") == f"t = {t}", f"t = {t} on the page")
            if t == len(PATH):
                break
            _until(lambda t=t: (out / step_file(t)).is_file(), f"explanation-t{t}.json", 120)
            expected = _expected(out, t)
            assert len(expected) == (STEP_PATHS if t < 6 else 0)  # t = 6, 7: one move from the goal, no crash
            _until(lambda t=t: f"t = {t}" in _text(browser, "crash-paths-caption"), f"the crash paths of t = {t}")
            assert _listed(browser) == expected and _drawn(browser) == len(expected)
            if not expected:
                assert "has no crash path" in _text(browser, "crash-paths-caption")
            assert browser.execute_script("return document.getElementById('crash-paths-empty').hidden;")
        # the goal (t = 8) planned nothing: no explanation, no paths, no error
        assert _listed(browser) == [] and _drawn(browser) == 0
        assert not browser.execute_script("return document.getElementById('crash-paths-empty').hidden;")
        mon.proc.stdin.close()
        assert mon.wait() == 5, "".join(mon.err)
        assert _closed(_port(url))
        assert not _severe(browser), _severe(browser)
    finally:
        mon.stop()


def test_serve_shows_a_stored_step_and_an_explain_step_file_as_it_appears(tmp_path, watch, browser):  # noqa: F811
    out = tmp_path / "run"
    _monitor(watch, out)  # no --explain-steps: no explanation files yet
    server = _Twinguard("serve", out)
    url = server.url()
    try:
        browser.get(url)
        _until(lambda: _text(browser, "now") == f"t = {len(PATH)}", "the last step")
        _slide(browser, 2)
        assert _listed(browser) == [] and _drawn(browser) == 0  # nothing explained: nothing shown
        r = subprocess.run(
            [sys.executable, "-m", "twinguard", "explain", out, "--step", "2"], capture_output=True, text=True
        )
        assert r.returncode == 0, r.stderr
        expected = _expected(out, 2)
        assert len(expected) == 10  # explain's default k
        _until(lambda: _listed(browser) == expected, "the paths of explain --step 2 listed")
        assert _drawn(browser) == len(expected)
        _slide(browser, 3)  # another step: its plan is not explained
        assert _listed(browser) == [] and _drawn(browser) == 0
        assert not _severe(browser), _severe(browser)
    finally:
        server.stop()
    assert _closed(_port(url))
