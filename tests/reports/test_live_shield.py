"""The live page of a shielded mission (``monitor --pilot``): the step's shield record (budget, who
proposed, who flew) and every proposal blocked up to the shown step, listed and drawn on the map,
in a real headless browser on ``twinguard serve``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.monitor.test_monitor import MISSION
from tests.reports.test_html_report import browser  # noqa: F401  (the browser fixture)
from tests.reports.test_live import _closed, _port, _severe, _text, _Twinguard, _until
from tests.support import write_scenario


@pytest.fixture(scope="module")
def shielded(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("live-shield")
    scen = write_scenario(base, **MISSION)
    out = base / "run"
    args = ["monitor", scen, "--seed", 1, "--pilot", "adversarial", "--out", out, "-q", "--no-html"]
    r = subprocess.run(
        [sys.executable, "-m", "twinguard", *map(str, args)], capture_output=True, text=True, timeout=600
    )
    assert r.returncode in (0, 1, 5, 6), r.stderr
    return out


def _blocked_items(browser):  # noqa: F811
    return browser.execute_script(
        "return Array.from(document.querySelectorAll('#shield-blocked li'))"
        ".map(li => [Number(li.dataset.t), li.dataset.proposed, li.dataset.flown]);"
    )


def _field(browser, name: str) -> str:  # noqa: F811
    return browser.execute_script(
        f"return document.querySelector('#shield-now dd[data-field=\"{name}\"]').textContent;"
    )


def test_the_live_page_shows_the_blocked_proposals(shielded, browser):  # noqa: F811
    steps = [json.loads(x) for x in (shielded / "mission.jsonl").read_text().splitlines()]
    steps = [r for r in steps if r.get("kind") == "step"]
    blocked = [r for r in steps if r["shield"]["blocked"]]
    assert len(blocked) >= 2, "the adversarial pilot gets blocked on this mission"
    server = _Twinguard("serve", shielded)
    url = server.url()
    try:
        browser.get(url)
        last = steps[-1]["t"]
        _until(lambda: _text(browser, "now") == f"t = {last}", "the last step")
        assert _blocked_items(browser) == [[r["t"], r["shield"]["proposed"], r["shield"]["flown"]] for r in blocked]
        assert browser.execute_script("return document.querySelectorAll('#map .blocked-arrow').length;") == len(blocked)
        assert _field(browser, "pilot") == "adversarial"
        assert _text(browser, "shield-empty") and browser.execute_script(
            "return document.getElementById('shield-empty').hidden;"
        )
        # back to the first blocked step: the list and the map hold only what was blocked up to it
        first = blocked[0]
        browser.execute_script(
            f"const s = document.getElementById('slider'); s.value = '{first['t']}';"
            "s.dispatchEvent(new Event('input'));"
        )
        _until(lambda: _text(browser, "now") == f"t = {first['t']}", "the slider at the first block")
        assert _blocked_items(browser) == [[first["t"], first["shield"]["proposed"], first["shield"]["flown"]]]
        assert _field(browser, "blocked") == "yes" and _field(browser, "proposed") == first["shield"]["proposed"]
        assert _field(browser, "flown") == f"{first['shield']['flown']} ({first['shield']['by']})"
        assert browser.execute_script("return document.querySelectorAll('#map .blocked-arrow').length;") == 1
        assert not _severe(browser), _severe(browser)
    finally:
        server.stop()
    assert _closed(_port(url))
